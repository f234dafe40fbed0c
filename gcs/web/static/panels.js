// The panels beside the views: the target and formation numbers (the terminal view's), the
// vehicle table and the events. Each panel has update(frame).
import { fixed, statusClass, utc } from "./svg.js";

// The entries [name, value, class] as dt/dd pairs: rebuilt when the names change, else
// only the values that changed are written (no layout work for what stays).
function rows(dl, entries) {
  const names = entries.map((e) => e[0]).join("|");
  if (dl.dataset.names === names) {
    entries.forEach(([, value, cls], i) => {
      const dd = dl.children[2 * i + 1];
      if (dd.textContent !== value) dd.textContent = value;
      if (dd.className !== (cls || "")) dd.className = cls || "";
    });
    return;
  }
  dl.dataset.names = names;
  dl.replaceChildren();
  for (const [name, value, cls] of entries) {
    const dt = document.createElement("dt");
    dt.textContent = name;
    const dd = document.createElement("dd");
    dd.textContent = value;
    dd.dataset.name = name;
    if (cls) dd.className = cls;
    dl.append(dt, dd);
  }
}

export class TargetPanel {
  constructor(dl) { this.dl = dl; }

  update(frame) {
    const est = frame.estimate;
    const entries = [["track", est ? est.status : "none", est && est.status === "confirmed" ? "good" : "warn"]];
    if (est && est.p) {
      const [major, minor, angle] = est.ellipse;
      entries.push(
        ["position", `${fixed(est.p[0])} ${fixed(est.p[1])} m`],
        ["velocity", `${fixed(est.v[0])} ${fixed(est.v[1])} m/s (${fixed(est.speed)} m/s)`],
        ["1-sigma ellipse", `${fixed(major, 2)} x ${fixed(minor, 2)} m at ${fixed((angle * 180) / Math.PI, 0)}°`],
        ["last fused", `${fixed(est.age)} s ago`],
      );
    }
    if (frame.truth) {
      const p = frame.truth.targets[0];
      const off = est && est.p ? ` (estimate off by ${fixed(Math.hypot(est.p[0] - p[0], est.p[1] - p[1]), 2)} m)` : "";
      entries.push(["truth", `${fixed(p[0])} ${fixed(p[1])} m${off}`]);
    }
    entries.push(
      ["orbit error", frame.orbit_error === null ? "-" : `${fixed(frame.orbit_error, 2)} m (r_d ${frame.r_d} m)`],
      ["guidance", frame.guidance + (frame.search_radius === null ? "" : ` (radius ${fixed(frame.search_radius)} m)`),
        frame.guidance === "tracking" ? "" : "warn"],
    );
    rows(this.dl, entries);
  }
}

export class FormationPanel {
  constructor(dl) { this.dl = dl; }

  update(frame) {
    const members = frame.members.length ? frame.members.join(" ") : "none";
    let commands = `${fixed(frame.command_rate)} Hz, ${frame.commands_sent} sent`;
    if (frame.behind) commands += ` · behind: under ${Math.round(frame.rate_floor * 100)}% of ${frame.rate} Hz`;
    if (frame.late_steps) commands += ` · ${frame.late_steps} agent steps late`;
    const entries = [
      ["members", `N = ${frame.members.length} (${members})`],
      ["centre", `${fixed(frame.centre[0])} ${fixed(frame.centre[1])} ${fixed(frame.centre[2])} m`],
      ["sphere r_a", `${frame.r_a} m`],
      ["commands", commands, frame.behind ? "bad" : ""],
      ["bus drops", String(frame.drops_total), frame.drops_total ? "bad" : ""],
    ];
    for (const [key, reason, n] of frame.drops) entries.push(["", `${n} x ${key}: ${reason}`]);
    rows(this.dl, entries);
  }
}

const COLUMNS = ["id", "role", "autopilot", "mode", "armed", "link_age", "battery",
  "formation_error", "status", "geo"];

function cell(v, column) {
  if (!v.p && column !== "id" && column !== "role") return column === "status" ? ["no state", "dim"] : ["-", "dim"];
  switch (column) {
    case "id": return [String(v.id), ""];
    case "role": return [v.role, v.role === "leader" || v.role === "member" ? "good" : "dim"];
    case "armed": return [v.armed ? "yes" : "no", v.armed ? "" : "dim"];
    case "link_age": return [`${fixed(v.link_age)} s`, v.stale ? "bad" : ""];
    case "battery": return v.battery === null ? ["-", "dim"] : [`${Math.round(v.battery * 100)} %`, ""];
    case "formation_error": return v.formation_error === null ? ["-", "dim"] : [`${fixed(v.formation_error, 2)} m`, ""];
    case "status": return [v.status, `status ${statusClass(v.status)}-text`];
    case "geo": return [`${v.lat.toFixed(6)}, ${v.lon.toFixed(6)}`, "dim"];
    default: return [String(v[column]), ""];
  }
}

// One row per vehicle (tr data-id, td data-col); a click selects the vehicle (highlighted
// here and on the map: the set per-vehicle actions will act on).
export class VehicleTable {
  constructor(table, app) {
    this.body = table.tBodies[0];
    this.app = app;
    this.rows = new Map();
  }

  row(id) {
    let tr = this.rows.get(id);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.id = id;
      for (const column of COLUMNS) {
        const td = document.createElement("td");
        td.dataset.col = column;
        tr.append(td);
      }
      tr.addEventListener("click", () => this.app.toggleSelected(id));
      this.rows.set(id, tr);
    }
    return tr;
  }

  update(frame) {
    const ids = new Set(frame.vehicles.map((v) => v.id));
    for (const [id, tr] of this.rows) if (!ids.has(id)) { tr.remove(); this.rows.delete(id); }
    for (const v of frame.vehicles) {
      const tr = this.row(v.id);
      tr.classList.toggle("selected", this.app.selected.has(v.id));
      tr.classList.toggle("gone", v.role === "gone");
      if (tr.dataset.status !== (v.status || "")) tr.dataset.status = v.status || "";
      tr.title = v.p ? `x ${fixed(v.p[0], 2)} y ${fixed(v.p[1], 2)} z ${fixed(v.p[2], 2)} m · alt ${fixed(v.alt)} m AMSL` : "";
      COLUMNS.forEach((column, i) => {
        const [text, cls] = cell(v, column);
        const td = tr.cells[i];
        if (td.textContent !== text) td.textContent = text;
        if (td.className !== cls) td.className = cls;
      });
    }
    const order = frame.vehicles.map((v) => this.rows.get(v.id));
    if (order.some((tr, i) => this.body.children[i] !== tr)) this.body.append(...order);
  }
}

// The station's latest events, newest first: the agents' status transitions and the
// autopilots' messages they relay ("autopilot SEVERITY: text"). `heard` keeps every event
// this page was shown, oldest first (the last HEARD_KEPT).
const HEARD_KEPT = 1000;

export class EventLog {
  constructor(table) { this.body = table.tBodies[0]; this.key = ""; this.heard = []; this.seen = new Set(); }

  remember(events) {
    for (const e of events) {
      const key = `${e.id}:${e.t}:${e.detail}`;
      if (this.seen.has(key)) continue;
      this.seen.add(key);
      this.heard.push(e);
      if (this.heard.length > HEARD_KEPT) {
        const old = this.heard.shift();
        this.seen.delete(`${old.id}:${old.t}:${old.detail}`);
      }
    }
  }

  update(frame) {
    const key = frame.events.map((e) => `${e.id}:${e.t}`).join(",");
    if (key === this.key) return;
    this.key = key;
    this.remember(frame.events);
    this.body.replaceChildren();
    for (const e of [...frame.events].reverse()) {
      const tr = document.createElement("tr");
      for (const text of [utc(e.t), String(e.id), e.status, e.detail]) {
        const td = document.createElement("td");
        td.textContent = text;
        tr.append(td);
      }
      tr.cells[2].className = `${statusClass(e.status)}-text`;
      this.body.append(tr);
    }
  }
}

// The active alarms (the station's, as in the terminal view's red line): one item each,
// the bar hidden while there is none.
export class AlarmBar {
  constructor(bar) { this.bar = bar; this.key = null; }

  update(frame) {
    const alarms = frame.alarms || [];
    const key = alarms.map((a) => `${a.key}=${a.text}`).join("|");
    if (key === this.key) return;
    this.key = key;
    this.bar.hidden = alarms.length === 0;
    this.bar.replaceChildren();
    for (const a of alarms) {
      const item = document.createElement("span");
      item.dataset.key = a.key;
      item.textContent = a.text;
      this.bar.append(item);
    }
  }
}
