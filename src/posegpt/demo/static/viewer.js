// A skeleton in 3D on a 2D canvas: perspective camera orbiting the body (drag to orbit,
// wheel to zoom), a ground grid, the bones' shadows on the floor, left/right colours.
// Joints are y-up metres, as the server sends them (posegpt.demo.server.motion_payload).

const LEFT = new Set([1, 4, 7, 10, 13, 16, 18, 20, 22]);
const RIGHT = new Set([2, 5, 8, 11, 14, 17, 19, 21, 23]);
const HEAD = 15;
const COLOURS = { left: "#2f6fde", right: "#d9480f", centre: "#344054" };

// A camera several views share, so that orbiting one orbits all of them.
export class Camera {
  constructor() {
    this.yaw = 0.6;
    this.pitch = 0.35;
    this.distance = 3.2;
    this.listeners = new Set();
  }

  orbit(dx, dy) {
    this.yaw -= dx * 0.01;
    this.pitch = Math.min(1.45, Math.max(-0.05, this.pitch + dy * 0.01));
    this.changed();
  }

  zoom(delta) {
    this.distance = Math.min(25, Math.max(1.2, this.distance * Math.exp(delta * 0.001)));
    this.changed();
  }

  changed() {
    for (const listener of this.listeners) listener();
  }
}

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const unit = (a) => {
  const n = Math.hypot(a[0], a[1], a[2]) || 1;
  return [a[0] / n, a[1] / n, a[2] / n];
};

export class SkeletonView {
  // sample: {frames, joints (flat T*24*3)}; parents: the skeleton's parent of each joint.
  constructor(canvas, sample, parents, camera) {
    this.canvas = canvas;
    this.sample = sample;
    this.parents = parents;
    this.camera = camera;
    this.joints = Float32Array.from(sample.joints);
    this.count = parents.length;
    let floor = Infinity;
    for (let i = 1; i < this.joints.length; i += 3) floor = Math.min(floor, this.joints[i]);
    this.floor = floor;
    this.frame = 0;
    this.bindPointer();
    camera.listeners.add(() => this.draw(this.frame));
  }

  bindPointer() {
    let last = null;
    this.canvas.addEventListener("pointerdown", (e) => {
      last = [e.clientX, e.clientY];
      this.canvas.setPointerCapture(e.pointerId);
    });
    this.canvas.addEventListener("pointermove", (e) => {
      if (!last) return;
      this.camera.orbit(e.clientX - last[0], e.clientY - last[1]);
      last = [e.clientX, e.clientY];
    });
    const stop = () => { last = null; };
    this.canvas.addEventListener("pointerup", stop);
    this.canvas.addEventListener("pointercancel", stop);
    this.canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.camera.zoom(e.deltaY);
    }, { passive: false });
  }

  joint(frame, j) {
    const k = (frame * this.count + j) * 3;
    return [this.joints[k], this.joints[k + 1], this.joints[k + 2]];
  }

  // The camera's frame: it looks at the pelvis (on the ground plane) from yaw and pitch.
  view(frame) {
    const root = this.joint(frame, 0);
    const target = [root[0], this.floor + 0.9, root[2]];
    const c = this.camera;
    const eye = [
      target[0] + c.distance * Math.cos(c.pitch) * Math.sin(c.yaw),
      target[1] + c.distance * Math.sin(c.pitch),
      target[2] + c.distance * Math.cos(c.pitch) * Math.cos(c.yaw),
    ];
    const forward = unit(sub(target, eye));
    const right = unit(cross(forward, [0, 1, 0]));
    const up = cross(right, forward);
    return { eye, forward, right, up, target };
  }

  draw(frame) {
    this.frame = Math.min(frame, this.sample.frames - 1);
    const canvas = this.canvas;
    const width = canvas.clientWidth || 320;
    const height = canvas.clientHeight || 240;
    const scale = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(width * scale)) {
      canvas.width = Math.round(width * scale);
      canvas.height = Math.round(height * scale);
    }
    const g = canvas.getContext("2d");
    g.setTransform(scale, 0, 0, scale, 0, 0);
    const sky = g.createLinearGradient(0, 0, 0, height);
    sky.addColorStop(0, "#eef2f8");
    sky.addColorStop(1, "#dde3ec");
    g.fillStyle = sky;
    g.fillRect(0, 0, width, height);
    const v = this.view(this.frame);
    const focal = height / (2 * Math.tan((45 * Math.PI) / 360));
    const project = (p) => {
      const d = sub(p, v.eye);
      const z = dot(d, v.forward);
      if (z < 0.05) return null;
      return [width / 2 + (focal * dot(d, v.right)) / z, height / 2 - (focal * dot(d, v.up)) / z, z];
    };
    this.drawGrid(g, v, project);
    const bones = [];
    for (let j = 1; j < this.count; j++) {
      const a = this.joint(this.frame, this.parents[j]);
      const b = this.joint(this.frame, j);
      bones.push({ j, a, b });
    }
    g.lineCap = "round";
    g.strokeStyle = "rgba(20, 24, 36, 0.22)";
    for (const { a, b } of bones) {  // shadows: the bones dropped onto the floor
      const pa = project([a[0], this.floor, a[2]]);
      const pb = project([b[0], this.floor, b[2]]);
      if (!pa || !pb) continue;
      g.lineWidth = Math.max(1, (focal * 0.05) / ((pa[2] + pb[2]) / 2));
      this.line(g, pa, pb);
    }
    const drawn = bones
      .map(({ j, a, b }) => ({ j, pa: project(a), pb: project(b) }))
      .filter(({ pa, pb }) => pa && pb)
      .sort((x, y) => y.pa[2] + y.pb[2] - (x.pa[2] + x.pb[2]));  // far bones first
    for (const { j, pa, pb } of drawn) {
      const side = LEFT.has(j) ? "left" : RIGHT.has(j) ? "right" : "centre";
      g.strokeStyle = COLOURS[side];
      g.lineWidth = Math.max(1.5, (focal * 0.045) / ((pa[2] + pb[2]) / 2));
      this.line(g, pa, pb);
    }
    const head = project(this.joint(this.frame, HEAD));
    if (head) {
      g.fillStyle = COLOURS.centre;
      g.beginPath();
      g.arc(head[0], head[1], Math.max(3, (focal * 0.1) / head[2]), 0, 2 * Math.PI);
      g.fill();
    }
  }

  line(g, a, b) {
    g.beginPath();
    g.moveTo(a[0], a[1]);
    g.lineTo(b[0], b[1]);
    g.stroke();
  }

  // Grid lines every 0.5 m around the body, fading with distance, so travel shows.
  drawGrid(g, v, project) {
    const step = 0.5;
    const reach = 6;
    const cx = Math.round(v.target[0] / step) * step;
    const cz = Math.round(v.target[2] / step) * step;
    g.lineWidth = 1;
    for (let i = -reach / step; i <= reach / step; i++) {
      for (const axis of [0, 2]) {
        const fixed = (axis === 0 ? cx : cz) + i * step;
        const pts = [];
        for (let k = -reach / step; k <= reach / step; k++) {
          const free = (axis === 0 ? cz : cx) + k * step;
          const p = axis === 0 ? [fixed, this.floor, free] : [free, this.floor, fixed];
          pts.push(project(p));
        }
        const fade = 1 - Math.abs(i) / (reach / step + 1);
        g.strokeStyle = `rgba(100, 112, 133, ${0.35 * fade})`;
        for (let k = 1; k < pts.length; k++) {
          if (pts[k - 1] && pts[k]) this.line(g, pts[k - 1], pts[k]);
        }
      }
    }
  }
}
