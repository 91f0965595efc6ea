//! The world the tool touches, by penalty contact at the tool point (a sphere): the ground
//! as soil (normal spring–damper, Coulomb friction, digging resistance that grows with
//! depth), rocks (stiff spheres), and standing trees the felling head can grab, saw through,
//! carry and drop on a bunch. Forces are those of the environment on the tool, in C0.

use nalgebra::{Vector2, Vector3};

/// Velocity scale of the smoothed friction and digging resistance, m/s.
const SLIP_SCALE_M_PER_S: f64 = 0.02;
/// Gravity, m/s².
const G: f64 = 9.806_65;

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
    },
    /// Cut and carried by the head.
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
            saw_running: false,
            saw_rate_m_per_s: 0.12,
            tool_radius_m,
        }
    }

    /// Nothing to touch: no ground, rocks or trees.
    pub fn is_empty(&self) -> bool {
        self.ground.is_none() && self.rocks.is_empty() && self.trees.is_empty()
    }

    /// The force of the environment on the tool at `tool_m` moving at `velocity_m_per_s`, N.
    pub fn contact_force(
        &self,
        tool_m: &Vector3<f64>,
        velocity_m_per_s: &Vector3<f64>,
    ) -> Vector3<f64> {
        let r = self.tool_radius_m;
        let mut force = Vector3::zeros();
        if let Some(g) = self.ground {
            let depth = g.height_m + r - tool_m.z;
            if depth > 0.0 {
                let normal = (g.stiffness_n_per_m * depth
                    - g.damping_n_s_per_m * velocity_m_per_s.z)
                    .max(0.0);
                let slip = Vector3::new(velocity_m_per_s.x, velocity_m_per_s.y, 0.0);
                let resist = g.friction * normal + g.digging_n_per_m * depth;
                force +=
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
                force += n * normal
                    - slip * (rock.friction * normal / (slip.norm() + SLIP_SCALE_M_PER_S));
            }
        }
        for tree in &self.trees {
            let (height, axis_offset) = (
                tool_m.z - self.ground.map_or(f64::NEG_INFINITY, |g| g.height_m),
                Vector2::new(tool_m.x, tool_m.y) - tree.base_m,
            );
            match tree.state {
                TreeState::Standing if height >= 0.0 && height <= tree.height_m => {
                    let distance = axis_offset.norm();
                    let depth = r + tree.diameter_m / 2.0 - distance;
                    if depth > 0.0 && distance > 0.0 {
                        let n = axis_offset / distance;
                        force += Vector3::new(n.x, n.y, 0.0) * (2e5 * depth);
                    }
                }
                // The grab arms hold the head to the rooted trunk.
                TreeState::Held { .. } => {
                    force -= Vector3::new(axis_offset.x, axis_offset.y, 0.0) * 1e6
                }
                TreeState::Carried => force -= Vector3::z() * tree.mass_kg() * G,
                _ => {}
            }
        }
        force
    }

    /// Closes the grab arms: the nearest standing tree whose trunk is within `reach_m` of the
    /// head, at a height between 0 and 2 m above the ground, is held.
    pub fn grab(&mut self, head_m: &Vector3<f64>, reach_m: f64) -> Option<WorldEvent> {
        let ground = self.ground.map_or(f64::NEG_INFINITY, |g| g.height_m);
        let height = head_m.z - ground;
        let head = Vector2::new(head_m.x, head_m.y);
        let (index, _) = self
            .trees
            .iter()
            .enumerate()
            .filter(|(_, t)| t.state == TreeState::Standing && (0.0..=2.0).contains(&height))
            .map(|(i, t)| (i, (head - t.base_m).norm()))
            .filter(|(_, d)| *d <= reach_m)
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        self.trees[index].state = TreeState::Held { cut: 0.0 };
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

    /// Advances the saw by `dt_s`: a held tree is cut at the saw rate over its diameter.
    pub fn advance(&mut self, dt_s: f64) -> Option<WorldEvent> {
        if !self.saw_running {
            return None;
        }
        for (i, tree) in self.trees.iter_mut().enumerate() {
            if let TreeState::Held { cut } = &mut tree.state {
                *cut += self.saw_rate_m_per_s * dt_s / tree.diameter_m;
                if *cut >= 1.0 {
                    tree.state = TreeState::Carried;
                    return Some(WorldEvent::Cut(i));
                }
            }
        }
        None
    }
}
