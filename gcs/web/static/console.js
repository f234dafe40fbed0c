// The web console's page: one server-sent event stream from the ground station (a `layout`
// event, then `frame` events), drawn by the views and panels. It sends nothing to the
// station but the operator's confirmed commands, and those only when the console was
// started with control (control.js).
//
// A replay (`swarm replay FOLDER --web`) draws the frames it asks for at the times of its
// slider instead (replay.js).
//
// window.swarmConsole is the page's state, for the curious and for the tests: layout and
// frame (the last received), selected (vehicle ids picked in the table), stats (frames
// received and their rate, measured here), events.heard (every event shown), replay (its
// time, playing, speed) in a replay.
import { PlanView, SideView } from "./map.js";
import { ControlPanel } from "./control.js";
import { AlarmBar, EventLog, FormationPanel, TargetPanel, VehicleTable } from "./panels.js";
import { Replay } from "./replay.js";
import { utc } from "./svg.js";

const RATE_WINDOW = 2000; // ms over which the shown rate is measured

function setText(id, text) {
  const node = document.getElementById(id);
  if (node.textContent !== text) node.textContent = text;
}

// Frames received, as this page sees them: count, first and last arrival (ms, page clock),
// and frames per whole second since the first (`perSecond`, the last 3600).
class Stats {
  constructor() {
    this.frames = 0;
    this.first = null;
    this.last = null;
    this.perSecond = [];
    this.recent = [];
  }

  count(now) {
    if (this.first === null) this.first = now;
    this.last = now;
    this.frames += 1;
    const second = Math.floor((now - this.first) / 1000);
    while (this.perSecond.length <= second) this.perSecond.push(0);
    this.perSecond[second] += 1;
    if (this.perSecond.length > 3600) { this.perSecond.shift(); this.first += 1000; }
    this.recent.push(now);
    while (this.recent[0] < now - RATE_WINDOW) this.recent.shift();
  }

  // Frames a second over the last RATE_WINDOW ms, and over the whole connection.
  get rate() {
    const n = this.recent.length;
    return n < 2 ? 0 : ((n - 1) * 1000) / (this.recent[n - 1] - this.recent[0]);
  }

  get mean() {
    return this.frames < 2 ? 0 : ((this.frames - 1) * 1000) / (this.last - this.first);
  }
}

class Console {
  constructor() {
    this.layout = null;
    this.frame = null;
    this.selected = new Set();
    this.stats = new Stats();
    this.plan = new PlanView(document.getElementById("plan"), this);
    this.side = new SideView(document.getElementById("side"), this, this.plan);
    this.panels = [
      this.plan, this.side,
      new TargetPanel(document.getElementById("target")),
      new FormationPanel(document.getElementById("formation")),
      new VehicleTable(document.getElementById("vehicles"), this),
      this.events = new EventLog(document.getElementById("events")),
      new AlarmBar(document.getElementById("alarms")),
      new ControlPanel(document.getElementById("control"), document.getElementById("control-badge"), this),
    ];
    document.getElementById("follow").addEventListener("click", () => {
      this.plan.setFollow(true);
      this.redraw();
    });
    document.getElementById("whole").addEventListener("click", () => this.plan.wholeMission());
  }

  // A replay when the layout says so (its own clock), else the live stream.
  async start() {
    const layout = await (await fetch("/api/layout")).json();
    if (layout.replay) {
      this.setLayout(layout);
      this.replay = new Replay(this, layout.replay, layout.update_hz);
    } else {
      this.connect();
    }
  }

  connect() {
    const source = new EventSource("/api/stream");
    const connection = document.getElementById("connection");
    source.addEventListener("open", () => { connection.textContent = "live"; connection.className = "good"; });
    source.addEventListener("error", () => { connection.textContent = "reconnecting"; connection.className = "bad"; });
    source.addEventListener("layout", (ev) => this.setLayout(JSON.parse(ev.data)));
    source.addEventListener("frame", (ev) => this.update(JSON.parse(ev.data)));
    this.source = source;
  }

  setLayout(layout) {
    const first = this.layout === null;
    this.layout = layout;
    document.getElementById("mission").textContent = `mission ${layout.mission}`;
    document.title = `swarm gcs · ${layout.mission}`;
    if (first) for (const panel of this.panels) if (panel.setLayout) panel.setLayout(layout);
  }

  update(frame) {
    this.stats.count(performance.now());
    this.frame = frame;
    this.render();
  }

  render() {
    const frame = this.frame;
    if (!this.layout || !frame) return;
    setText("clock", `${utc(frame.t)} UTC`);
    setText("fleet", `${frame.vehicles.length} vehicles`);
    setText("page-rate", `${this.stats.rate.toFixed(1)} Hz`);
    for (const panel of this.panels) panel.update(frame);
  }

  // Draw the last frame again (a new size, a selection), without counting it.
  redraw() {
    this.plan.viewKey = "";
    this.render();
  }

  toggleSelected(id) {
    if (this.selected.has(id)) this.selected.delete(id);
    else this.selected.add(id);
    this.redraw();
  }

  clearSelected() {
    this.selected.clear();
    this.redraw();
  }

  // The cursor's mission-frame position and its lat/lon on the tangent plane at the origin.
  showCursor(xy) {
    const out = document.getElementById("cursor");
    if (!xy || !this.layout) { out.textContent = "cursor: -"; return; }
    const [x, y] = xy;
    const { origin, metres_per_degree: m } = this.layout;
    const lat = origin.lat + y / m.lat;
    const lon = origin.lon + x / m.lon;
    out.dataset.x = x;
    out.dataset.y = y;
    out.dataset.lat = lat;
    out.dataset.lon = lon;
    out.textContent = `cursor: x ${x.toFixed(1)} m, y ${y.toFixed(1)} m · ` +
      `${Math.abs(lat).toFixed(7)}° ${lat >= 0 ? "N" : "S"}, ${Math.abs(lon).toFixed(7)}° ${lon >= 0 ? "E" : "W"}`;
  }
}

const app = new Console();
window.swarmConsole = app;
app.start();
