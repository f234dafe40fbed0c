// The plan view (mission frame, east right, north up, one scale for both) and the side view
// (east against altitude, sharing the plan's east axis). Everything is drawn in pixels
// from mission-frame metres by the view's own transform; each vehicle's element carries
// its mission-frame position and state time as data attributes (data-x, data-y, data-z,
// data-t), the values it was drawn from.
import { Keyed, clear, el, niceStep, set, statusColour } from "./svg.js";

const TRAIL_SECONDS = 30;
const TRAIL_STEP = 0.2; // s between kept trail points
const GRID_PX = 90; // about this many pixels between grid lines
const MIN_SPAN = 12; // m: the follow view never zooms in closer
const HEADING_SPEED = 0.3; // m/s: slower, the heading shown is the last one
const NEAR_OBSTACLE = 10; // m
const ARC_POINTS = 3600; // points on a geofence circle (under a metre apart up to 500 m)

// The bounding box [x0, y0, x1, y1] of points [[x, y], ...], grown by pad metres.
function bounds(points, pad) {
  const xs = points.map((p) => p[0]);
  const ys = points.map((p) => p[1]);
  return [Math.min(...xs) - pad, Math.min(...ys) - pad, Math.max(...xs) + pad, Math.max(...ys) + pad];
}

export class PlanView {
  constructor(svg, app) {
    this.svg = svg;
    this.app = app;
    this.view = { cx: 0, cy: 0, s: 10 }; // centre (m) and pixels per metre
    this.follow = true;
    this.viewKey = "";
    this.trails = new Map(); // id -> [[x, y, t], ...]
    this.headings = new Map(); // id -> degrees clockwise from north
    this.layers = {};
    for (const name of ["grid", "mission", "trails", "formation", "target", "vehicles", "labels"]) {
      this.layers[name] = el(svg, "g", {}, name);
    }
    this.vehicles = new Keyed(this.layers.vehicles, (id) => this.makeVehicle(id));
    this.trailLines = new Keyed(this.layers.trails, () => el(this.layers.trails, "polyline", {}, "trail"));
    this.bindPointer();
    this.measure();
    new ResizeObserver(() => { this.measure(); this.app.redraw(); }).observe(svg);
  }

  // The size in pixels, read only when it changes (reading it after drawing would make the
  // browser lay the page out again at every frame).
  measure() {
    this.width = this.svg.clientWidth || 800;
    this.height = this.svg.clientHeight || 600;
  }

  // Mission-frame metres -> pixels, and back.
  px(x, y) {
    const { cx, cy, s } = this.view;
    return [this.width / 2 + (x - cx) * s, this.height / 2 - (y - cy) * s];
  }

  world(px, py) {
    const { cx, cy, s } = this.view;
    return [cx + (px - this.width / 2) / s, cy - (py - this.height / 2) / s];
  }

  fit(box) {
    const [x0, y0, x1, y1] = box;
    const w = Math.max(x1 - x0, MIN_SPAN);
    const h = Math.max(y1 - y0, MIN_SPAN);
    return { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, s: Math.min(this.width / w, this.height / h) };
  }

  // The box the follow view keeps in sight: the vehicles, the centre, the target, and the
  // obstacles whose avoidance ellipse is within NEAR_OBSTACLE of a vehicle.
  actionBox(frame) {
    const layout = this.app.layout;
    const points = [];
    const placed = frame ? frame.vehicles.filter((v) => v.p).map((v) => v.p) : [];
    points.push(...placed);
    if (frame) {
      points.push(frame.centre);
      if (frame.estimate && frame.estimate.p) points.push(frame.estimate.p);
      if (frame.truth) points.push(...frame.truth.targets);
    }
    for (const o of layout.obstacles) {
      const [x, y] = o.centre;
      const [a, b] = o.ellipse;
      if (placed.some((p) => Math.hypot(p[0] - x, p[1] - y) - Math.max(a, b) < NEAR_OBSTACLE)) {
        points.push([x - a, y - b], [x + a, y + b]);
      }
    }
    if (!points.length) points.push(...layout.starts, ...layout.targets_start, layout.centre_start);
    return bounds(points, Math.max(layout.r_a, layout.r_d) + 2);
  }

  wholeMission() {
    const layout = this.app.layout;
    const points = [...layout.starts, ...layout.targets_start];
    if (layout.fence) {
      const { centre: [x, y], radius: r } = layout.fence;
      points.push([x - r, y - r], [x + r, y + r]);
    }
    if (layout.fence_polygon) points.push(...layout.fence_polygon);
    for (const o of layout.obstacles) {
      const [x, y] = o.centre;
      points.push([x - o.ellipse[0], y - o.ellipse[1]], [x + o.ellipse[0], y + o.ellipse[1]]);
    }
    this.setFollow(false);
    this.view = this.fit(bounds(points, 5));
    this.draw();
  }

  setFollow(on) {
    this.follow = on;
    document.getElementById("follow").classList.toggle("on", on);
  }

  // Follow: re-fit when something of the action leaves the view or the view is much
  // wider than the action.
  track(frame) {
    const wanted = this.fit(this.actionBox(frame));
    const [x0, y0, x1, y1] = this.actionBox(frame);
    const [a, b] = this.px(x0, y0);
    const [c, d] = this.px(x1, y1);
    const inside = a >= 0 && c <= this.width && d >= 0 && b <= this.height;
    if (!inside || wanted.s > 2.5 * this.view.s) this.view = wanted;
  }

  bindPointer() {
    const svg = this.svg;
    let drag = null;
    svg.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      const rect = svg.getBoundingClientRect();
      const [x, y] = this.world(ev.clientX - rect.left, ev.clientY - rect.top);
      const k = Math.exp(-ev.deltaY * 0.0015);
      const { cx, cy, s } = this.view;
      this.view = { cx: x - (x - cx) / k, cy: y - (y - cy) / k, s: s * k };
      this.setFollow(false);
      this.draw();
    }, { passive: false });
    svg.addEventListener("pointerdown", (ev) => {
      drag = { x: ev.clientX, y: ev.clientY, cx: this.view.cx, cy: this.view.cy };
      svg.setPointerCapture(ev.pointerId);
    });
    svg.addEventListener("pointerup", () => { drag = null; });
    svg.addEventListener("pointermove", (ev) => {
      const rect = svg.getBoundingClientRect();
      this.app.showCursor(this.world(ev.clientX - rect.left, ev.clientY - rect.top));
      if (!drag) return;
      const s = this.view.s;
      this.view = { ...this.view, cx: drag.cx - (ev.clientX - drag.x) / s, cy: drag.cy + (ev.clientY - drag.y) / s };
      this.setFollow(false);
      this.draw();
    });
    svg.addEventListener("pointerleave", () => this.app.showCursor(null));
  }

  setLayout() {
    this.view = this.fit(this.actionBox(null));
    this.viewKey = "";
  }

  update(frame) {
    this.remember(frame);
    if (this.follow) this.track(frame);
    this.draw();
  }

  resetTrails() {
    this.trails.clear();
  }

  // Trails and headings from the frames seen since the page opened (or the replay's seek).
  remember(frame) {
    for (const v of frame.vehicles) {
      if (!v.p) continue;
      const trail = this.trails.get(v.id) || [];
      const last = trail[trail.length - 1];
      if (!last || v.t - last[2] >= TRAIL_STEP) trail.push([v.p[0], v.p[1], v.t]);
      while (trail.length && trail[0][2] < v.t - TRAIL_SECONDS) trail.shift();
      this.trails.set(v.id, trail);
      if (Math.hypot(v.v[0], v.v[1]) > HEADING_SPEED) {
        this.headings.set(v.id, (Math.atan2(v.v[0], v.v[1]) * 180) / Math.PI);
      }
    }
  }

  draw() {
    const layout = this.app.layout;
    if (!layout) return;
    const key = `${this.view.cx},${this.view.cy},${this.view.s},${this.width},${this.height}`;
    if (key !== this.viewKey) {
      this.viewKey = key;
      this.drawGrid();
      this.drawMission(layout);
    }
    const frame = this.app.frame;
    if (frame) this.drawFrame(frame);
  }

  drawGrid() {
    const g = this.layers.grid;
    clear(g);
    const step = niceStep(GRID_PX / this.view.s);
    const [x0, y1] = this.world(0, 0);
    const [x1, y0] = this.world(this.width, this.height);
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const [px] = this.px(x, 0);
      el(g, "line", { x1: px, y1: 0, x2: px, y2: this.height, "data-axis": "x", "data-value": x },
        Math.abs(x) < step / 2 ? "axis" : "");
      if (px > 40) el(g, "text", { x: px + 3, y: this.height - 4 }).textContent = `${+x.toFixed(6)} m`;
    }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const [, py] = this.px(0, y);
      el(g, "line", { x1: 0, y1: py, x2: this.width, y2: py, "data-axis": "y", "data-value": y },
        Math.abs(y) < step / 2 ? "axis" : "");
      if (py < this.height - 16) el(g, "text", { x: 4, y: py - 3 }).textContent = `${+y.toFixed(6)} m`;
    }
    const bar = step * this.view.s;
    el(g, "line", { x1: 60, y1: 16, x2: 60 + bar, y2: 16 }, "scale-bar");
    el(g, "text", { x: 66 + bar, y: 20 }).textContent =
      `${+step.toFixed(6)} m grid · x east, y north (mission frame, origin at 0, 0)`;
  }

  drawMission(layout) {
    const g = this.layers.mission;
    clear(g);
    const s = this.view.s;
    if (layout.fence) {
      for (const points of this.visibleArcs(layout.fence.centre, layout.fence.radius)) {
        el(g, "polyline", { points: points.join(" ") }, "fence");
      }
    }
    if (layout.fence_polygon) {
      const points = layout.fence_polygon.map((p) => this.px(p[0], p[1]).join(",")).join(" ");
      el(g, "polygon", { points }, "fence");
    }
    for (const o of layout.obstacles) {
      const [x, y] = this.px(o.centre[0], o.centre[1]);
      const [l1, l2] = o.half_extents;
      el(g, "ellipse", { cx: x, cy: y, rx: o.ellipse[0] * s, ry: o.ellipse[1] * s }, "avoidance");
      el(g, "rect", { x: x - l1 * s, y: y - l2 * s, width: 2 * l1 * s, height: 2 * l2 * s }, "obstacle-box");
    }
    for (const p of layout.starts) {
      const [x, y] = this.px(p[0], p[1]);
      el(g, "path", { d: `M${x - 4},${y}h8M${x},${y - 4}v8` }, "start");
    }
  }

  // The parts of a circle (centre, radius m) near the view, as runs of pixel points: a
  // geofence hundreds of metres wide is never stroked (and dashed) whole at every frame.
  visibleArcs(centre, radius) {
    const pad = 50;
    const runs = [];
    let run = [];
    for (let i = 0; i <= ARC_POINTS; i++) {
      const a = (2 * Math.PI * i) / ARC_POINTS;
      const [x, y] = this.px(centre[0] + radius * Math.cos(a), centre[1] + radius * Math.sin(a));
      if (x > -pad && x < this.width + pad && y > -pad && y < this.height + pad) {
        run.push(`${x.toFixed(1)},${y.toFixed(1)}`);
      } else if (run.length) {
        runs.push(run);
        run = [];
      }
    }
    if (run.length) runs.push(run);
    return runs;
  }

  makeVehicle(id) {
    const g = el(this.layers.vehicles, "g", { "data-id": id }, "vehicle");
    el(g, "circle", { r: 12 }, "selection");
    el(g, "path", { d: "M0,-10L7,7L0,3L-7,7Z" }, "glyph");
    el(g, "text", { x: 10, y: -8 }, "vehicle-label").textContent = String(id);
    return g;
  }

  drawFrame(frame) {
    const s = this.view.s;
    // formation: the sphere's plan circle and its centre; the orbit r_d around the target
    const f = this.layers.formation;
    clear(f);
    const [cx, cy] = this.px(frame.centre[0], frame.centre[1]);
    el(f, "circle", { cx, cy, r: frame.r_a * s }, "sphere");
    el(f, "path", { d: `M${cx - 7},${cy}h14M${cx},${cy - 7}v14`, "data-x": frame.centre[0], "data-y": frame.centre[1] }, "centre");
    // the target: the estimate, its 1-sigma ellipse and velocity, the orbit; the truth
    const t = this.layers.target;
    clear(t);
    const est = frame.estimate;
    if (est && est.p) {
      const [ex, ey] = this.px(est.p[0], est.p[1]);
      el(t, "circle", { cx: ex, cy: ey, r: frame.r_d * s }, "orbit");
      const [major, minor, angle] = est.ellipse;
      if (major !== null && minor !== null) {
        el(t, "ellipse", {
          cx: ex, cy: ey, rx: Math.max(major * s, 1), ry: Math.max(minor * s, 1),
          transform: `rotate(${(-(angle || 0) * 180) / Math.PI} ${ex} ${ey})`,
        }, "estimate-ellipse");
      }
      const [vx, vy] = this.px(est.p[0] + est.v[0], est.p[1] + est.v[1]);
      el(t, "line", { x1: ex, y1: ey, x2: vx, y2: vy }, "estimate-velocity");
      el(t, "circle", { cx: ex, cy: ey, r: 4, "data-x": est.p[0], "data-y": est.p[1], "data-status": est.status }, "estimate-dot");
    }
    for (const p of frame.truth ? frame.truth.targets : []) {
      const [x, y] = this.px(p[0], p[1]);
      el(t, "rect", { x: x - 5, y: y - 5, width: 10, height: 10, "data-x": p[0], "data-y": p[1] }, "truth-mark");
    }
    // trails and vehicles
    const placed = frame.vehicles.filter((v) => v.p);
    const lines = this.trailLines.sync(placed.map((v) => v.id));
    for (const v of placed) {
      const points = (this.trails.get(v.id) || []).map((q) => this.px(q[0], q[1]).join(",")).join(" ");
      set(lines.get(v.id), { points, stroke: statusColour(v.status) });
    }
    const nodes = this.vehicles.sync(placed.map((v) => v.id));
    for (const v of placed) {
      const [x, y] = this.px(v.p[0], v.p[1]);
      const node = nodes.get(v.id);
      set(node, {
        transform: `translate(${x} ${y})`, "data-x": v.p[0], "data-y": v.p[1], "data-z": v.p[2],
        "data-t": v.t, "data-status": v.status, "data-role": v.role,
        "data-selected": this.app.selected.has(v.id) ? "yes" : "no",
        opacity: v.role === "gone" ? 0.45 : 1,
      });
      const glyph = node.querySelector(".glyph");
      const ring = { leader: "var(--leader)", member: "var(--member)" }[v.role];
      set(glyph, {
        transform: `rotate(${this.headings.get(v.id) || 0})`,
        fill: statusColour(v.status), stroke: ring || statusColour(v.status),
        "stroke-width": v.role === "leader" ? 3 : 1.5,
        "stroke-dasharray": ring ? "none" : "3 2", "fill-opacity": ring ? 1 : 0.35,
      });
      node.querySelector(".selection").style.display = this.app.selected.has(v.id) ? "" : "none";
    }
  }
}

export class SideView {
  constructor(svg, app, plan) {
    this.svg = svg;
    this.app = app;
    this.plan = plan;
    this.g = el(svg, "g");
    this.measure();
    new ResizeObserver(() => this.measure()).observe(svg);
  }

  measure() {
    this.width = this.svg.clientWidth || this.plan.width;
    this.height = this.svg.clientHeight || 180;
  }

  setLayout() {}

  // The altitudes shown: the vehicles and the sphere, with a margin; the band's edges are
  // drawn where they fall inside, else named at the edge.
  zRange(frame, layout) {
    const zs = [layout.terrain, frame.centre[2] - frame.r_a, frame.centre[2] + frame.r_a];
    for (const v of frame.vehicles) if (v.p) zs.push(v.p[2]);
    const lo = Math.min(...zs) - 1.5;
    const hi = Math.max(...zs) + 2.5;
    return hi - lo < 8 ? [lo - (8 - hi + lo) / 2, hi + (8 - hi + lo) / 2] : [lo, hi];
  }

  update(frame) {
    const layout = this.app.layout;
    if (!layout) return;
    const g = this.g;
    clear(g);
    const plan = this.plan;
    const width = this.width;
    const [z0, z1] = this.zRange(frame, layout);
    const h = this.height;
    const sz = (h - 20) / (z1 - z0);
    const pz = (z) => h - 14 - (z - z0) * sz;
    const px = (x) => plan.px(x, 0)[0] * (width / plan.width);
    const step = niceStep(40 / sz);
    for (let z = Math.ceil(z0 / step) * step; z <= z1; z += step) {
      el(g, "line", { x1: 0, y1: pz(z), x2: width, y2: pz(z) }, "grid-line").setAttribute("stroke", "#26303a");
      el(g, "text", { x: 4, y: pz(z) - 2 }, "axis-label").textContent = `${+z.toFixed(6)} m`;
    }
    const [floor, ceiling] = layout.altitude;
    if (floor > z0) {
      el(g, "rect", { x: 0, y: pz(Math.min(floor, z1)), width, height: Math.max(pz(z0) - pz(Math.min(floor, z1)), 0) }, "band-out");
      if (floor < z1) el(g, "line", { x1: 0, y1: pz(floor), x2: width, y2: pz(floor) }, "band-edge");
    }
    if (ceiling < z1) {
      el(g, "rect", { x: 0, y: pz(z1), width, height: Math.max(pz(Math.max(ceiling, z0)) - pz(z1), 0) }, "band-out");
      if (ceiling > z0) el(g, "line", { x1: 0, y1: pz(ceiling), x2: width, y2: pz(ceiling) }, "band-edge");
    }
    const band = el(g, "text", { x: width - 8, y: 12, "text-anchor": "end" }, "axis-label");
    band.textContent = `side view, east against altitude · altitude band ${floor}–${ceiling} m` +
      (ceiling > z1 ? " (ceiling above)" : "");
    el(g, "line", { x1: 0, y1: pz(layout.terrain), x2: width, y2: pz(layout.terrain) }, "ground");
    for (const o of layout.obstacles) {
      const [x, , z] = o.centre;
      const [l1, , l3] = o.half_extents;
      el(g, "rect", { x: px(x - o.ellipse[0]), y: pz(o.band[1]), width: px(x + o.ellipse[0]) - px(x - o.ellipse[0]), height: pz(o.band[0]) - pz(o.band[1]) }, "avoidance");
      el(g, "rect", { x: px(x - l1), y: pz(z + l3), width: px(x + l1) - px(x - l1), height: pz(z - l3) - pz(z + l3) }, "obstacle-box");
    }
    const [cx, , cz] = frame.centre;
    const sx = px(1) - px(0);
    el(g, "ellipse", { cx: px(cx), cy: pz(cz), rx: frame.r_a * sx, ry: frame.r_a * sz }, "sphere");
    el(g, "path", { d: `M${px(cx) - 6},${pz(cz)}h12M${px(cx)},${pz(cz) - 6}v12` }, "centre");
    const est = frame.estimate;
    if (est && est.p) el(g, "circle", { cx: px(est.p[0]), cy: pz(layout.terrain), r: 4 }, "estimate-dot");
    for (const p of frame.truth ? frame.truth.targets : []) {
      el(g, "rect", { x: px(p[0]) - 4, y: pz(p[2]) - 4, width: 8, height: 8 }, "truth-mark");
    }
    for (const v of frame.vehicles) {
      if (!v.p) continue;
      el(g, "circle", {
        cx: px(v.p[0]), cy: pz(v.p[2]), r: 5, fill: statusColour(v.status),
        stroke: v.role === "leader" ? "var(--leader)" : "none", "stroke-width": 2,
        "data-id": v.id, "data-z": v.p[2],
      }, "side-vehicle");
      el(g, "text", { x: px(v.p[0]) + 7, y: pz(v.p[2]) - 5 }, "vehicle-label").textContent = String(v.id);
    }
  }
}
