// The 3D twin: the server's GLB of the machine and its world (/api/machines/{id}/model.glb),
// joints posed from /machine/joints (each joint node's rotation is Rz(θ)), the base tilted
// on its tracks from /machine/tip, the cylinders
// and the bucket's four-bar links re-aimed between their pins, the contact-force arrow at the tool (1 m per 20 kN,
// as in the server's snapshots), the commanded target as a ghost marker, an orbit camera and
// the presets side, top, operator and iso.

import * as THREE from 'three';
import { el } from './ui.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const X = new THREE.Vector3(1, 0, 0);
const Z = new THREE.Vector3(0, 0, 1);
/** Forces under this are not drawn: the estimate's noise in free motion is about 1 kN. */
const MIN_ARROW_N = 2000;
/** At most this many renders a second: the stream's rate (`/machine/joints` at 50 Hz), no more. */
const MAX_FPS = 50;
/**
 * Joint changes under this are not drawn (2 mm at 10 m of reach: under a pixel), so a
 * machine at rest, whose readings carry only sensor noise, is not rendered again.
 */
const VISIBLE_RAD = 2e-4;
/** Force changes under this do not move the arrow (1 cm at 1 m per 20 kN). */
const VISIBLE_N = 200;

/**
 * How the twin is drawn: `high` (multisampled, at the display's pixel ratio) or `low` (no
 * multisampling, half the pixels each way, scaled up: a quarter of the work). Chosen in
 * localStorage `hydrotwin.twin-quality`; else `low` where WebGL runs on the CPU (SwiftShader,
 * llvmpipe), `high` on a GPU.
 */
export function renderQuality() {
  let chosen = null;
  try { chosen = localStorage.getItem('hydrotwin.twin-quality'); } catch { /* private mode */ }
  if (chosen === 'high' || chosen === 'low') return chosen;
  try {
    const gl = document.createElement('canvas').getContext('webgl2');
    const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
    const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : '';
    gl?.getExtension('WEBGL_lose_context')?.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(name) ? 'low' : 'high';
  } catch {
    return 'high';
  }
}

/**
 * At `low`, every surface of `root` shaded as Lambert (diffuse only) instead of the GLB's
 * physically based material: the same colours, a fraction of the work per pixel on a CPU.
 */
function diffuseOnly(root) {
  const swapped = new Map();
  root.traverse((node) => {
    if (!node.isMesh || !node.material?.isMeshStandardMaterial) return;
    const m = node.material;
    if (!swapped.has(m)) {
      swapped.set(m, new THREE.MeshLambertMaterial({
        color: m.color, map: m.map, vertexColors: m.vertexColors, transparent: m.transparent,
        opacity: m.opacity, side: m.side, name: m.name,
      }));
      m.dispose();
    }
    node.material = swapped.get(m);
  });
}

/** A mesh of the world (the ground, a rock, a tree), not of the machine. */
function inWorld(node) {
  return node.parent?.name?.startsWith('ground') || Number.isInteger(node.parent?.userData?.tree);
}

/**
 * A two-bar cylinder piece's ends in the world: the barrel from the base pin (in the joint's
 * parent frame) towards the rod pin (in the joint's frame), the rod the other way.
 */
function twoBarEnds(extras, joint) {
  const base = new THREE.Vector3(...extras.base_pin_in_parent_of_joint_m);
  const rod = new THREE.Vector3(...extras.rod_pin_in_joint_m);
  const barrel = extras.kind === 'barrel';
  return (from, to) => {
    const b = base.clone().applyMatrix4(joint.parent.matrixWorld);
    const r = rod.clone().applyMatrix4(joint.matrixWorld);
    from.copy(barrel ? b : r);
    to.copy(barrel ? r : b);
    return true;
  };
}

/**
 * The four-bar's pins A, C, D, E in the joint's parent (the stick) frame at the joint angle
 * θ, as `FourBar::pins` in control-core: A = r1·u, E = L·u with u = (−cos α, sin α),
 * D = r4·(cos δ, sin δ) with δ = θ + γ + δ₀, C where |C − A| = r2 and |C − D| = r3 meet on
 * the `assembly` side of A→D. `null` where the loop does not close.
 */
export function fourBarPins(f, thetaRad) {
  const [r1, r2, r3, r4] = f.r_m;
  const u = [-Math.cos(f.alpha_rad), Math.sin(f.alpha_rad)];
  const a = [r1 * u[0], r1 * u[1]];
  const e = [f.l_m * u[0], f.l_m * u[1]];
  const delta = thetaRad + f.gamma_rad + f.crank_angle_at_zero_rad;
  const d = [r4 * Math.cos(delta), r4 * Math.sin(delta)];
  const v = [d[0] - a[0], d[1] - a[1]];
  const s2 = v[0] * v[0] + v[1] * v[1];
  const s = Math.sqrt(s2);
  const along = (r2 * r2 - r3 * r3 + s2) / (2 * s);
  const h2 = r2 * r2 - along * along;
  if (!(h2 >= 0 && s > 0)) return null;
  const h = f.assembly * Math.sqrt(h2);
  const c = [a[0] + (along * v[0] - h * v[1]) / s, a[1] + (along * v[1] + h * v[0]) / s];
  return { a, c, d, e };
}

/** A four-bar piece's ends: barrel E→C, rod C→E, side link A→C, H-link C→D. */
function fourBarEnds(extras, joint, hLink) {
  const pick = {
    barrel: ['e', 'c'], rod: ['c', 'e'], bar: hLink ? ['c', 'd'] : ['a', 'c'],
  }[extras.kind];
  const angle = new THREE.Quaternion();
  const axis = new THREE.Vector3();
  return (from, to) => {
    // The joint node carries only Rz(θ): read θ back from its rotation.
    angle.copy(joint.quaternion);
    axis.set(angle.x, angle.y, angle.z);
    const theta = 2 * Math.atan2(axis.dot(Z), angle.w);
    const pins = fourBarPins(extras, theta);
    if (!pins) return false;
    const [p, q] = pick.map((k) => pins[k]);
    from.set(p[0], p[1], 0).applyMatrix4(joint.parent.matrixWorld);
    to.set(q[0], q[1], 0).applyMatrix4(joint.parent.matrixWorld);
    return true;
  };
}

export class Twin {
  /** @param {HTMLElement} container */
  constructor(container) {
    this.container = container;
    // No preserveDrawingBuffer: the page's screenshots are of the composited page, and keeping the
    // buffer would cost a copy every frame.
    this.quality = renderQuality();
    this.renderer = new THREE.WebGLRenderer({ antialias: this.quality === 'high' });
    this.renderer.setPixelRatio(this.quality === 'high' ? Math.min(window.devicePixelRatio || 1, 2) : 0.5);
    this.renderer.outputColorSpace = THREE.SRGBColorSpace;
    this.renderer.domElement.setAttribute('data-testid', 'twin-canvas');
    container.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xb9d3ea);
    this.scene.add(new THREE.HemisphereLight(0xdfefff, 0x6b5a45, 1.4));
    const sun = new THREE.DirectionalLight(0xffffff, 2.2);
    sun.position.set(8, 14, 6);
    this.scene.add(sun);
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.1, 400);
    this.camera.position.set(12, 8, 12);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(0, 2, 0);
    this.controls.enableDamping = false;
    this.joints = []; // index -> node
    this.pieces = []; // two-bar cylinder pieces
    this.loaded = false;
    this.frames = 0;
    this.lastRender = 0;
    this.animation = 0;
    // One frame asked for at a time, and only while something changed (at most MAX_FPS a
    // second): an unchanged twin costs the page no animation frames at all.
    this.draw = () => {
      this.animation = 0;
      if (this.disposed || !this.changed) return;
      const now = performance.now();
      const interval = 1000 / MAX_FPS;
      const elapsed = now - this.lastRender;
      if (elapsed < interval - 1) {
        this.animation = requestAnimationFrame(this.draw);
        return;
      }
      // On the rate's cadence, not on this frame's: a frame that came late by part of an
      // interval does not push the next one back (which cost a whole frame every so often).
      const late = elapsed >= interval && elapsed < 2 * interval ? elapsed - interval : 0;
      this.lastRender = now - late;
      this.changed = false;
      this.renderer.render(this.scene, this.camera);
      this.frames += 1;
    };
    this.dirty = true;
    this.controls.addEventListener('change', () => { this.dirty = true; });
    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(container);
    this.resize();
  }

  /** Something changed: it is drawn at the next animation frame the rate allows. */
  set dirty(value) {
    this.changed = value;
    if (value && !this.animation && !this.disposed) this.animation = requestAnimationFrame(this.draw);
  }

  get dirty() {
    return this.changed;
  }

  resize() {
    const width = Math.max(this.container.clientWidth, 16);
    const height = Math.max(this.container.clientHeight, 16);
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  /** Loads the machine (and the scenario's world) from the server. */
  async load(machine, scenario) {
    const query = scenario ? `?scenario=${encodeURIComponent(scenario)}` : '';
    const gltf = await new GLTFLoader().loadAsync(`/api/machines/${encodeURIComponent(machine)}/model.glb${query}`);
    this.root = gltf.scene;
    this.scene.add(this.root);
    this.root.updateMatrixWorld(true);
    if (this.quality === 'low') diffuseOnly(this.root);
    this.root.traverse((node) => {
      const extras = node.userData || {};
      if (Number.isInteger(extras.joint)) this.joints[extras.joint] = node;
      if (node.name === 'undercarriage') this.base = node;
    });
    // C0's height above the ground: the base rocks about the point below it.
    this.baseHeightM = this.base ? this.base.position.z : 0;
    this.root.traverse((node) => {
      const extras = node.userData || {};
      const joint = extras.joint && typeof extras.joint === 'string' ? this.root.getObjectByName(extras.joint) : null;
      if (!joint || !joint.parent || !['barrel', 'rod', 'bar'].includes(extras.kind)) return;
      const ends = extras.linkage === 'two_bar' ? twoBarEnds(extras, joint)
        : extras.linkage === 'four_bar' ? fourBarEnds(extras, joint, node.name.endsWith('h_link')) : null;
      if (!ends) return;
      const rest = new THREE.Quaternion();
      node.getWorldQuaternion(rest);
      this.pieces.push({ node, ends, restQuaternion: rest, restDirection: X.clone().applyQuaternion(rest) });
    });
    this.tool = this.joints.length ? this.root.getObjectByName(`${this.joints[this.joints.length - 1].name}_mount`) : null;
    // The world's trees, each a node at its trunk's foot (extras.tree: its index), as they
    // stand at the start.
    this.trees = [];
    this.root.traverse((node) => {
      const index = node.userData?.tree;
      if (Number.isInteger(index)) {
        this.trees[index] = { node, parent: node.parent, position: node.position.clone(), quaternion: node.quaternion.clone(), state: 'standing' };
      }
    });
    this.arrow = new THREE.ArrowHelper(X, new THREE.Vector3(), 1, 0xe6140d, 0.4, 0.3);
    this.arrow.visible = false;
    this.ghost = new THREE.Mesh(
      new THREE.SphereGeometry(0.18, 16, 10),
      new (this.quality === 'low' ? THREE.MeshLambertMaterial : THREE.MeshStandardMaterial)({ color: 0x33aaff, transparent: true, opacity: 0.45 }),
    );
    this.ghost.visible = false;
    (this.base || this.root).add(this.ghost);
    this.scene.add(this.arrow);
    this.addGrid();
    this.frame('iso');
    this.loaded = true;
    this.dirty = true;
  }

  /**
   * Poses the joints (rad); NaN or null joints stay where they were. Unless `exactly`, a pose
   * within VISIBLE_RAD of the one shown is left (nothing to draw).
   */
  pose(jointsRad, exactly = false) {
    if (!this.loaded) return;
    const shown = this.shownJoints || [];
    const changed = jointsRad.some((theta, j) => Number.isFinite(theta) && !(Math.abs(theta - shown[j]) < VISIBLE_RAD));
    if (!changed && !exactly && jointsRad.length) return;
    this.shownJoints = jointsRad.length ? jointsRad.map((theta, j) => (Number.isFinite(theta) ? theta : shown[j])) : shown;
    jointsRad.forEach((theta, j) => {
      if (this.joints[j] && Number.isFinite(theta)) this.joints[j].quaternion.setFromAxisAngle(Z, theta);
    });
    this.root.updateMatrixWorld(true);
    const a = new THREE.Vector3();
    const b = new THREE.Vector3();
    const inverse = new THREE.Matrix4();
    for (const p of this.pieces) {
      if (!p.ends(a, b)) continue;
      const [from, to] = [a, b];
      const direction = to.clone().sub(from).normalize();
      const turn = new THREE.Quaternion().setFromUnitVectors(p.restDirection, direction);
      const world = new THREE.Matrix4().compose(from, turn.multiply(p.restQuaternion), new THREE.Vector3(1, 1, 1));
      inverse.copy(p.node.parent.matrixWorld).invert();
      world.premultiply(inverse).decompose(p.node.position, p.node.quaternion, p.node.scale);
    }
    this.root.updateMatrixWorld(true);
    this.dirty = true;
  }

  /**
   * The base's tilt on its tracks (/machine/tip `base`: roll about X, pitch about Y, rad;
   * heave of the point below C0, m): the undercarriage turns about that point on the ground,
   * `p = (0, 0, heave) + R·(p_C0 + h_b·Z)` with `R = Ry(pitch)·Rx(roll)`.
   */
  setBase(base) {
    if (!this.loaded || !this.base || !base) return;
    const { roll_rad: roll, pitch_rad: pitch, heave_m: heave } = base;
    if (![roll, pitch, heave].every(Number.isFinite)) return;
    const last = this.shownBase;
    if (last && Math.abs(roll - last[0]) < 1e-5 && Math.abs(pitch - last[1]) < 1e-5 && Math.abs(heave - last[2]) < 1e-4) return;
    this.shownBase = [roll, pitch, heave];
    this.base.quaternion.setFromEuler(new THREE.Euler(roll, pitch, 0, 'YXZ'));
    this.base.position.set(0, 0, this.baseHeightM).applyQuaternion(this.base.quaternion);
    this.base.position.z += heave;
    this.pose([]);
  }

  /**
   * The force estimate's first three operator coordinates (F_r, F_θ, F_z, N) as an arrow at
   * the tool: F = F_r·r̂ + F_θ·θ̂ + F_z·ẑ at the swing angle; 1 m per 20 kN, 0.5 to 4 m, from 2 kN.
   */
  setForce(force, swingRad) {
    if (!this.loaded || !this.tool) return;
    const ok = force && force.length >= 3 && force.slice(0, 3).every(Number.isFinite) && Number.isFinite(swingRad);
    const f = ok ? new THREE.Vector3(
      Math.cos(swingRad) * force[0] - Math.sin(swingRad) * force[1],
      Math.sin(swingRad) * force[0] + Math.cos(swingRad) * force[1],
      force[2],
    ) : null;
    const magnitude = f ? f.length() : 0;
    const visible = magnitude > MIN_ARROW_N;
    // Nothing to draw: still hidden, or the same arrow (within VISIBLE_N) at the same tool.
    if (!visible && !this.arrow.visible) return;
    const start = new THREE.Vector3();
    this.tool.getWorldPosition(start);
    if (visible && this.arrow.visible && this.shownForce && f.distanceTo(this.shownForce) < VISIBLE_N
      && start.distanceTo(this.arrow.position) < 0.002) return;
    this.shownForce = f && f.clone();
    this.arrow.visible = visible;
    if (this.arrow.visible) {
      // Scene Z-up to the root's Y-up.
      const direction = f.divideScalar(magnitude).transformDirection(this.base ? this.base.matrixWorld : this.root.matrixWorld);
      this.arrow.position.copy(start);
      this.arrow.setDirection(direction);
      const length = Math.min(Math.max(magnitude / 20e3, 0.5), 4);
      this.arrow.setLength(length, length * 0.25, length * 0.12);
    }
    this.dirty = true;
  }

  /** The task target `r, θ, z, …` (m, rad, m) as a ghost at `(r cos θ, r sin θ, z)` in C0. */
  setTarget(target) {
    if (!this.loaded) return;
    const ok = target && target.length >= 3 && target.slice(0, 3).every(Number.isFinite);
    const at = ok ? new THREE.Vector3(target[0] * Math.cos(target[1]), target[0] * Math.sin(target[1]), target[2]) : null;
    if (!ok && !this.ghost.visible) return;
    if (ok && this.ghost.visible && at.distanceTo(this.ghost.position) < 0.002) return;
    this.ghost.visible = !!ok;
    if (ok) this.ghost.position.copy(at);
    this.dirty = true;
  }

  /**
   * A ground grid of 1 m cells (every 5th line stronger) on the ground's top, 40 m across,
   * and axes beside the machine (red x forward, green y left, blue z up, 2 m long: the
   * scene's frame, Z-up, drawn in three.js's Y-up); the box's legend says the scale.
   */
  addGrid() {
    // The ground's top: below C0 by its height (the ground group also holds rocks and trees).
    const c0 = new THREE.Vector3();
    if (this.base) this.base.getWorldPosition(c0);
    const top = this.base ? c0.y - this.baseHeightM : 0;
    const fine = new THREE.GridHelper(40, 40, 0x5a5248, 0x7d7468);
    const coarse = new THREE.GridHelper(40, 8, 0x2f2a25, 0x2f2a25);
    for (const grid of [fine, coarse]) {
      grid.position.y = top + 0.01;
      grid.material.transparent = true;
      grid.material.opacity = grid === fine ? 0.35 : 0.6;
      grid.material.depthWrite = false;
      grid.name = 'grid';
      this.scene.add(grid);
    }
    // Scene x, y, z → three.js x, −z… : (x, y, z) → (x, z, −y).
    const axes = new THREE.Group();
    axes.name = 'axes';
    // Beside the machine (3 m behind and to its right), where the machine does not hide them.
    const at = new THREE.Vector3(c0.x - 3, top + 0.02, c0.z + 3);
    const arrow = (direction, colour) => new THREE.ArrowHelper(direction, at, 2, colour, 0.25, 0.12);
    axes.add(arrow(new THREE.Vector3(1, 0, 0), 0xd62d20), arrow(new THREE.Vector3(0, 0, -1), 0x24a148), arrow(new THREE.Vector3(0, 1, 0), 0x1f6fd6));
    this.scene.add(axes);
    this.grid = { top, cellM: 1, sizeM: 40 };
    this.container.append(el('div.twin-scale', { 'data-testid': 'twin-scale' },
      'grid 1 m (bold every 5 m) · axes 2 m: ', el('span.x', {}, 'x forward'), ' ', el('span.y', {}, 'y left'), ' ', el('span.z', {}, 'z up')));
  }

  /** Camera presets around the machine's bounds. */
  frame(preset) {
    const box = new THREE.Box3();
    this.root.traverse((node) => {
      if (node.isMesh && node.name !== 'ground' && !inWorld(node)) box.expandByObject(node);
    });
    if (box.isEmpty()) box.setFromObject(this.root);
    const centre = box.getCenter(new THREE.Vector3());
    const size = box.getSize(new THREE.Vector3()).length();
    const distance = Math.max(size, 4) * 1.1;
    const positions = {
      iso: new THREE.Vector3(0.7, 0.5, 0.7),
      side: new THREE.Vector3(0, 0.15, 1),
      top: new THREE.Vector3(0.001, 1, 0),
      operator: null,
    };
    const cab = this.joints[0] || this.base;
    if (preset === 'operator' && cab) {
      // From about the seat, in the turntable's frame (x forward, z up), looking ahead.
      this.camera.position.copy(new THREE.Vector3(0.4, 0.9, 1.8).applyMatrix4(cab.matrixWorld));
      this.controls.target.copy(new THREE.Vector3(6, 0, 0.2).applyMatrix4(cab.matrixWorld));
    } else {
      const direction = this.clearView(centre, distance, (positions[preset] || positions.iso).clone().normalize());
      this.camera.position.copy(centre).addScaledVector(direction, distance);
      this.controls.target.copy(centre);
    }
    this.controls.update();
    this.dirty = true;
  }

  /**
   * What the world's events did to tree `index` (`/events`: `grabbed`, `cut`, `bunched`): a
   * cut tree goes with the head (held by the grab arms), a bunched one lies on the ground
   * where the head dropped it, along the machine's x; `standing` puts it back as at the
   * start. Grabbed, it still stands.
   */
  treeEvent(kind, index) {
    const tree = this.trees?.[index];
    if (!tree) return;
    const { node } = tree;
    if (kind === 'standing') {
      tree.parent.add(node);
      node.position.copy(tree.position);
      node.quaternion.copy(tree.quaternion);
    } else if (kind === 'cut' && this.tool) {
      this.tool.attach(node);
    } else if (kind === 'bunched') {
      tree.parent.attach(node);
      // On the ground (the foot's height), lying: its up (z) turned to the machine's x.
      node.position.z = tree.position.z + 0.2;
      node.quaternion.setFromAxisAngle(new THREE.Vector3(0, 1, 0), Math.PI / 2);
    } else if (kind !== 'grabbed') {
      return;
    }
    tree.state = kind;
    this.dirty = true;
  }

  /** The trees as `events` (`{kind, index}`, in order) left them from the start. */
  treesAfter(events) {
    this.trees?.forEach((_, i) => this.treeEvent('standing', i));
    for (const e of events) this.treeEvent(e.kind, e.index);
  }

  /** The world's obstacles (rocks, trees: what stands on the ground), as boxes 0.5 m larger. */
  obstacles() {
    const boxes = [];
    this.root.traverse((node) => {
      if (node.isMesh && node.name !== 'ground' && inWorld(node)) {
        boxes.push(new THREE.Box3().setFromObject(node).expandByScalar(0.5));
      }
    });
    return boxes;
  }

  /**
   * A view direction from `centre` at `distance` like `wanted` whose camera is inside no
   * obstacle and sees the centre past them: `wanted`, else turned about the vertical by
   * 45° steps, else raised, else from above.
   */
  clearView(centre, distance, wanted) {
    const boxes = this.obstacles();
    const clear = (direction) => {
      const eye = centre.clone().addScaledVector(direction, distance);
      if (boxes.some((b) => b.containsPoint(eye))) return false;
      const ray = new THREE.Ray(eye, direction.clone().negate());
      const hit = new THREE.Vector3();
      return !boxes.some((b) => ray.intersectBox(b, hit) && hit.distanceTo(eye) < distance - 0.5 && !b.containsPoint(centre));
    };
    const up = new THREE.Vector3(0, 1, 0);
    for (const raise of [0, 0.4, 0.9]) {
      for (let turn = 0; turn < 8; turn += 1) {
        const d = wanted.clone().applyAxisAngle(up, (turn % 2 ? -1 : 1) * Math.ceil(turn / 2) * Math.PI / 4);
        d.y += raise;
        d.normalize();
        if (clear(d)) return d;
      }
    }
    return new THREE.Vector3(0.001, 1, 0);
  }

  dispose() {
    this.disposed = true;
    cancelAnimationFrame(this.animation);
    this.resizeObserver.disconnect();
    this.controls.dispose();
    this.renderer.dispose();
    this.renderer.domElement.remove();
  }
}
