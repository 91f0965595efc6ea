//! The world the tool touches, by penalty contact at the tool point (a sphere): the ground
//! as soil (normal spring–damper, Coulomb friction, digging resistance that grows with
//! depth), rocks (stiff spheres), standing trees the felling head can grab, saw through,
//! carry and drop on a bunch, and loads on the ground hooked to the tool by a sling.
//! Positions, velocities and forces are in the world frame W (C0 of the machine standing
//! level, [`super::base`]); forces are those on the tool.
//!
//! Every contact is passive: springs that depend on position alone, dampers and friction
//! that oppose the motion, loads that carry their own inertia and weight — so over a run
//! the environment's work on the tool never exceeds the energy it holds
//! ([`Environment::held_energy_j`]). The grab arms are the machine's own cylinders: they
//! close on a trunk at [`GRAB_SPEED_M_PER_S`] until their force reaches the pressure-limited
//! [`GRAB_FORCE_N`]; their work on the head is the machine's own, not the environment's.

use nalgebra::{Vector2, Vector3};

/// Velocity scale of the smoothed friction and digging resistance, m/s.
const SLIP_SCALE_M_PER_S: f64 = 0.02;
/// Gravity, m/s².
const G: f64 = 9.806_65;
/// Speed at which the grab arms close the gap between the head and the trunk, m/s.
pub const GRAB_SPEED_M_PER_S: f64 = 0.2;
/// Largest force the grab cylinders hold the head to the trunk with (their relief), N.
pub const GRAB_FORCE_N: f64 = 60e3;
/// Stiffness and damping of the closed grab arms, N/m and N·s/m.
const GRAB_STIFFNESS: (f64, f64) = (1e6, 2e4);
/// Stiffness of a standing trunk against the head, N/m.
const TRUNK_STIFFNESS_N_PER_M: f64 = 2e5;
/// A sling's damping in tension per N/m of its stiffness, s.
const SLING_DAMPING_S: f64 = 0.02;
/// The ground under a load: stiffness, damping (N/m, N·s/m) and the sliding friction's
/// viscous stand-in, N·s/m.
const LOAD_GROUND: (f64, f64, f64) = (1e7, 2e5, 1e5);
/// Air drag on a hanging load, N·s/m.
const LOAD_DRAG_N_S_PER_M: f64 = 200.0;

/// Soil at the ground plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ground {
    /// Height of the ground in C0, m.
    pub height_m: f64,
    /// Normal stiffness, N/m of penetration.
    pub stiffness_n_per_m: f64,
    /// Normal damping, N·s/m.
    pub damping_n_s_per_m: f64,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Digging resistance: tangential force per metre of depth while cutting, N/m.
    pub digging_n_per_m: f64,
}

impl Ground {
    /// Stiffness of the default soil, N/m.
    pub const SOIL_STIFFNESS_N_PER_M: f64 = 2e6;

    /// Soil at `height_m` in C0 of `stiffness_n_per_m`: damping 5·10⁴ N·s/m, friction 0.6,
    /// digging resistance 10⁵ N/m — the default world's, and every scenario's.
    pub fn soil(height_m: f64, stiffness_n_per_m: f64) -> Self {
        Self {
            height_m,
            stiffness_n_per_m,
            damping_n_s_per_m: 5e4,
            friction: 0.6,
            digging_n_per_m: 1e5,
        }
    }
}

/// A rock: a stiff sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rock {
    /// Centre in C0, m.
    pub centre_m: Vector3<f64>,
    /// Radius, m.
    pub radius_m: f64,
    /// Contact stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Contact damping, N·s/m.
    pub damping_n_s_per_m: f64,
    /// Friction coefficient.
    pub friction: f64,
}

/// What a tree is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TreeState {
    /// Rooted.
    Standing,
    /// In the grab arms, still rooted; `cut` runs from 0 to 1 while the saw runs.
    Held {
        /// Share of the trunk cut through.
        cut: f64,
        /// How far the arms still let the head stand off the trunk's axis, m: it closes at
        /// [`GRAB_SPEED_M_PER_S`] and opens when the cylinders are pushed past their relief.
        gap_m: f64,
    },
    /// Cut and carried by the head (its mass rides with the tool: [`Tree::mass_kg`]).
    Carried,
    /// Dropped on the bunch.
    Bunched,
}

/// A standing tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tree {
    /// Where the trunk meets the ground, in C0 x–y, m.
    pub base_m: Vector2<f64>,
    /// Trunk diameter at the cut, m.
    pub diameter_m: f64,
    /// Height, m.
    pub height_m: f64,
    /// State.
    pub state: TreeState,
}

impl Tree {
    /// Mass of a tapering trunk, `½·ρ·π·(d/2)²·h` with ρ = 900 kg/m³.
    pub fn mass_kg(&self) -> f64 {
        0.5 * 900.0 * std::f64::consts::PI * (self.diameter_m / 2.0).powi(2) * self.height_m
    }
}

/// A load resting on the ground, hooked to the tool by a sling (a point mass with the
/// sling, the ground under it and air drag).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Load {
    /// Position, W, m.
    pub position_m: Vector3<f64>,
    /// Velocity, W, m/s.
    pub velocity_m_per_s: Vector3<f64>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Sling length, m: taut beyond it, slack within.
    pub sling_m: f64,
    /// Sling stiffness in tension, N/m (a 2 m polyester round sling ≈ 5·10⁵, a chain ≈ 10⁷).
    pub sling_stiffness_n_per_m: f64,
    /// Where it started (its potential energy counts from there), m.
    pub start_height_m: f64,
}

impl Load {
    /// At rest on ground at height `ground_m` at `(x, y)`, sunk to where the ground carries
    /// its weight.
    pub fn resting(
        ground_m: f64,
        xy_m: Vector2<f64>,
        mass_kg: f64,
        sling_m: f64,
        sling_stiffness_n_per_m: f64,
    ) -> Self {
        let z = ground_m - mass_kg * G / LOAD_GROUND.0;
        Self {
            position_m: Vector3::new(xy_m.x, xy_m.y, z),
            velocity_m_per_s: Vector3::zeros(),
            mass_kg,
            sling_m,
            sling_stiffness_n_per_m,
            start_height_m: z,
        }
    }

    /// The sling's tension (N, ≥ 0) and its direction from the load to the tool.
    fn sling(&self, tool_m: &Vector3<f64>, tool_velocity: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let offset = tool_m - self.position_m;
        let length = offset.norm();
        let stretch = length - self.sling_m;
        if stretch <= 0.0 || length <= 0.0 {
            return (0.0, Vector3::zeros());
        }
        let n = offset / length;
        let rate = (tool_velocity - self.velocity_m_per_s).dot(&n);
        let k = self.sling_stiffness_n_per_m;
        ((k * stretch + k * SLING_DAMPING_S * rate).max(0.0), n)
    }
}

/// Something that happened in the environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorldEvent {
    /// Tree `index` is in the grab arms.
    Grabbed(usize),
    /// Tree `index` is cut through and carried.
    Cut(usize),
    /// Tree `index` was dropped on the bunch.
    Bunched(usize),
}

/// The world of one scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Environment {
    /// Soil, if any.
    pub ground: Option<Ground>,
    /// Rocks.
    pub rocks: Vec<Rock>,
    /// Trees.
    pub trees: Vec<Tree>,
    /// Loads hooked to the tool.
    pub loads: Vec<Load>,
    /// The saw is running.
    pub saw_running: bool,
    /// Saw feed rate through the trunk, m/s of diameter.
    pub saw_rate_m_per_s: f64,
    /// Radius of the tool sphere at the tool point (bucket tip or saw), m.
    pub tool_radius_m: f64,
}

impl Environment {
    /// Nothing to touch.
    pub fn empty(tool_radius_m: f64) -> Self {
        Self {
            ground: None,
            rocks: Vec::new(),
            trees: Vec::new(),
            loads: Vec::new(),
            saw_running: false,
            saw_rate_m_per_s: 0.12,
            tool_radius_m,
        }
    }

    /// Nothing to touch: no ground, rocks or trees.
    pub fn is_empty(&self) -> bool {
        self.ground.is_none()
            && self.rocks.is_empty()
            && self.trees.is_empty()
            && self.loads.is_empty()
    }

    /// The forces on the tool at `tool_m` moving at `velocity_m_per_s`, W.
    pub fn contact(&self, tool_m: &Vector3<f64>, velocity_m_per_s: &Vector3<f64>) -> Contact {
        let r = self.tool_radius_m;
        let mut contact = Contact::default();
        let force = &mut contact.environment_n;
        if let Some(g) = self.ground {
            let depth = g.height_m + r - tool_m.z;
            if depth > 0.0 {
                let normal = (g.stiffness_n_per_m * depth
                    - g.damping_n_s_per_m * velocity_m_per_s.z)
                    .max(0.0);
                let slip = Vector3::new(velocity_m_per_s.x, velocity_m_per_s.y, 0.0);
                let resist = g.friction * normal + g.digging_n_per_m * depth;
                *force +=
                    Vector3::z() * normal - slip * (resist / (slip.norm() + SLIP_SCALE_M_PER_S));
            }
        }
        for rock in &self.rocks {
            let offset = tool_m - rock.centre_m;
            let distance = offset.norm();
            let depth = rock.radius_m + r - distance;
            if depth > 0.0 && distance > 0.0 {
                let n = offset / distance;
                let normal = (rock.stiffness_n_per_m * depth
                    - rock.damping_n_s_per_m * velocity_m_per_s.dot(&n))
                .max(0.0);
                let slip = velocity_m_per_s - n * velocity_m_per_s.dot(&n);
                *force += n * normal
                    - slip * (rock.friction * normal / (slip.norm() + SLIP_SCALE_M_PER_S));
            }
        }
        for tree in &self.trees {
            let height = tool_m.z - self.ground.map_or(f64::NEG_INFINITY, |g| g.height_m);
            let axis_offset = Vector2::new(tool_m.x, tool_m.y) - tree.base_m;
            let distance = axis_offset.norm();
            match tree.state {
                TreeState::Standing if height >= 0.0 && height <= tree.height_m => {
                    let depth = r + tree.diameter_m / 2.0 - distance;
                    if depth > 0.0 && distance > 0.0 {
                        let n = axis_offset / distance;
                        *force += Vector3::new(n.x, n.y, 0.0) * (TRUNK_STIFFNESS_N_PER_M * depth);
                    }
                }
                // The grab arms pull the head towards the rooted trunk's axis once it stands
                // further off than they let it.
                TreeState::Held { gap_m, .. } if distance > gap_m && distance > 0.0 => {
                    let n = axis_offset / distance;
                    let rate = n.dot(&Vector2::new(velocity_m_per_s.x, velocity_m_per_s.y));
                    let pull = (GRAB_STIFFNESS.0 * (distance - gap_m) + GRAB_STIFFNESS.1 * rate)
                        .clamp(0.0, GRAB_FORCE_N);
                    contact.grab_n -= Vector3::new(n.x, n.y, 0.0) * pull;
                }
                _ => {}
            }
        }
        for load in &self.loads {
            let (tension, n) = load.sling(tool_m, velocity_m_per_s);
            contact.environment_n -= n * tension;
        }
        contact
    }

    /// Energy the environment holds now with the tool at `tool_m`, J: the soil's, rocks' and
    /// trunks' springs, the loads' slings, ground springs, motion and height above where
    /// they started.
    pub fn held_energy_j(&self, tool_m: &Vector3<f64>) -> f64 {
        let r = self.tool_radius_m;
        let mut held = 0.0;
        if let Some(g) = self.ground {
            let depth = g.height_m + r - tool_m.z;
            if depth > 0.0 {
                held += 0.5 * g.stiffness_n_per_m * depth * depth;
            }
        }
        for rock in &self.rocks {
            let depth = rock.radius_m + r - (tool_m - rock.centre_m).norm();
            if depth > 0.0 {
                held += 0.5 * rock.stiffness_n_per_m * depth * depth;
            }
        }
        for tree in &self.trees {
            let height = tool_m.z - self.ground.map_or(f64::NEG_INFINITY, |g| g.height_m);
            let distance = (Vector2::new(tool_m.x, tool_m.y) - tree.base_m).norm();
            if tree.state == TreeState::Standing && height >= 0.0 && height <= tree.height_m {
                let depth = r + tree.diameter_m / 2.0 - distance;
                if depth > 0.0 {
                    held += 0.5 * TRUNK_STIFFNESS_N_PER_M * depth * depth;
                }
            }
        }
        let ground = self.ground.map(|g| g.height_m);
        for load in &self.loads {
            let stretch = ((tool_m - load.position_m).norm() - load.sling_m).max(0.0);
            held += 0.5 * load.sling_stiffness_n_per_m * stretch * stretch
                + 0.5 * load.mass_kg * load.velocity_m_per_s.norm_squared()
                + load.mass_kg * G * (load.position_m.z - load.start_height_m);
            if let Some(z) = ground {
                let depth = (z - load.position_m.z).max(0.0);
                held += 0.5 * LOAD_GROUND.0 * depth * depth;
            }
        }
        held
    }

    /// Closes the grab arms: the nearest standing tree whose trunk is within `reach_m` of the
    /// head, at a height between 0 and 2 m above the ground, is held; the arms start from
    /// where the head stands and close on the trunk at [`GRAB_SPEED_M_PER_S`].
    pub fn grab(&mut self, head_m: &Vector3<f64>, reach_m: f64) -> Option<WorldEvent> {
        let ground = self.ground.map_or(f64::NEG_INFINITY, |g| g.height_m);
        let height = head_m.z - ground;
        let head = Vector2::new(head_m.x, head_m.y);
        let (index, distance) = self
            .trees
            .iter()
            .enumerate()
            .filter(|(_, t)| t.state == TreeState::Standing && (0.0..=2.0).contains(&height))
            .map(|(i, t)| (i, (head - t.base_m).norm()))
            .filter(|(_, d)| *d <= reach_m)
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        self.trees[index].state = TreeState::Held {
            cut: 0.0,
            gap_m: distance,
        };
        Some(WorldEvent::Grabbed(index))
    }

    /// Opens the grab arms: a carried tree drops on the bunch, a held uncut one stands again.
    pub fn release(&mut self) -> Option<WorldEvent> {
        let mut event = None;
        for (i, tree) in self.trees.iter_mut().enumerate() {
            match tree.state {
                TreeState::Carried => {
                    tree.state = TreeState::Bunched;
                    event = Some(WorldEvent::Bunched(i));
                }
                TreeState::Held { .. } => tree.state = TreeState::Standing,
                _ => {}
            }
        }
        event
    }

    /// The mass carried in the head now (cut trees), kg.
    pub fn carried_kg(&self) -> f64 {
        self.trees
            .iter()
            .filter(|t| t.state == TreeState::Carried)
            .map(Tree::mass_kg)
            .sum()
    }

    /// Advances the world by `dt_s` with the tool at `tool_m` moving at `velocity_m_per_s`
    /// (W): the grab arms close (or yield past their relief), the saw cuts a held tree at its
    /// feed rate, the loads move (semi-implicit Euler).
    pub fn advance(
        &mut self,
        dt_s: f64,
        tool_m: &Vector3<f64>,
        velocity_m_per_s: &Vector3<f64>,
    ) -> Option<WorldEvent> {
        let mut event = None;
        let head = Vector2::new(tool_m.x, tool_m.y);
        let ground = self.ground.map(|g| g.height_m);
        for (i, tree) in self.trees.iter_mut().enumerate() {
            let TreeState::Held { cut, gap_m } = &mut tree.state else {
                continue;
            };
            let distance = (head - tree.base_m).norm();
            *gap_m = (*gap_m - GRAB_SPEED_M_PER_S * dt_s)
                .max(distance - GRAB_FORCE_N / GRAB_STIFFNESS.0)
                .max(0.0);
            if self.saw_running {
                *cut += self.saw_rate_m_per_s * dt_s / tree.diameter_m;
                if *cut >= 1.0 {
                    tree.state = TreeState::Carried;
                    event = Some(WorldEvent::Cut(i));
                }
            }
        }
        for load in &mut self.loads {
            let (tension, n) = load.sling(tool_m, velocity_m_per_s);
            let mut force = n * tension
                - Vector3::z() * load.mass_kg * G
                - load.velocity_m_per_s * LOAD_DRAG_N_S_PER_M;
            if let Some(z) = ground {
                let depth = z - load.position_m.z;
                if depth > 0.0 {
                    let (k, c, slide) = LOAD_GROUND;
                    let v = load.velocity_m_per_s;
                    force.z += (k * depth - c * v.z).max(0.0);
                    force.x -= slide * v.x;
                    force.y -= slide * v.y;
                }
            }
            load.velocity_m_per_s += force * (dt_s / load.mass_kg);
            load.position_m += load.velocity_m_per_s * dt_s;
        }
        event
    }
}

/// The forces on the tool, W, N.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// Of the environment: soil, rocks, trunks, slings.
    pub environment_n: Vector3<f64>,
    /// Of the grab arms holding the head to a trunk (the machine's own cylinders).
    pub grab_n: Vector3<f64>,
}

impl Contact {
    /// Both together: what the tool feels from outside the arm.
    pub fn total_n(&self) -> Vector3<f64> {
        self.environment_n + self.grab_n
    }
}
