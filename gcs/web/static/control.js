// The page's commands (only when the console was started with control): the actions for
// the vehicles selected in the table or on the map (none selected: all of them), each
// asked first on the page and sent only on "confirm", with the console's key from the
// page's address (#key=...) in the X-Swarm-Key header. The panel shows the question, the
// station's answer and, from the frames, each request's outcome as the agents tell it.
const ACTIONS = ["arm-takeoff", "start", "hold", "land", "rtl"];

function whom(selected, n) {
  if (selected.length === 0) return `all ${n} vehicle${n === 1 ? "" : "s"}`;
  return `vehicle${selected.length > 1 ? "s" : ""} ${selected.join(", ")}`;
}

export class ControlPanel {
  constructor(panel, badge, app) {
    this.panel = panel;
    this.badge = badge;
    this.app = app;
    this.pending = null; // {action, vehicles} awaiting confirmation
    this.key = new URLSearchParams(location.hash.slice(1)).get("key");
    this.whom = panel.querySelector("#selection");
    this.ask = panel.querySelector("#question");
    this.answer = panel.querySelector("#answer");
    this.outcomes = panel.querySelector("#outcomes");
    for (const action of ACTIONS) {
      const button = document.createElement("button");
      button.dataset.action = action;
      button.textContent = action;
      button.addEventListener("click", () => this.propose(action));
      panel.querySelector("#actions").append(button);
    }
    panel.querySelector("#confirm").addEventListener("click", () => this.confirm());
    panel.querySelector("#cancel").addEventListener("click", () => this.cancel("cancelled"));
    panel.querySelector("#select-all").addEventListener("click", () => this.app.clearSelected());
  }

  setLayout(layout) {
    const control = layout.view_only === false;
    this.panel.hidden = !control;
    this.badge.textContent = control ? (this.key ? "control" : "control: no key") : "view only";
    this.badge.className = `badge${control ? " control" : ""}`;
    this.badge.title = control
      ? "this page can command the swarm: every action is confirmed first"
      : "this page cannot command the swarm: use the terminal view or `swarm action`";
  }

  selection() {
    return [...this.app.selected].sort((a, b) => a - b);
  }

  propose(action) {
    const vehicles = this.selection();
    const n = this.app.frame ? this.app.frame.vehicles.length : 0;
    this.pending = { action, vehicles };
    this.ask.querySelector("span").textContent =
      `${action} ${whom(vehicles, n)} of mission ${this.app.layout.mission}?`;
    this.ask.hidden = false;
  }

  cancel(why) {
    if (this.pending) this.answer.textContent = `${this.pending.action} ${why}`;
    this.pending = null;
    this.ask.hidden = true;
  }

  async confirm() {
    const pending = this.pending;
    if (!pending) return;
    this.pending = null;
    this.ask.hidden = true;
    this.answer.textContent = `sending ${pending.action}…`;
    try {
      const response = await fetch("/api/action", {
        method: "POST",
        headers: { "Content-Type": "application/json", "X-Swarm-Key": this.key || "" },
        body: JSON.stringify({ ...pending, confirmed: true }),
      });
      const text = await response.text();
      if (!response.ok) {
        this.answer.textContent = `refused: ${text.trim()}`;
        this.answer.className = "bad";
        return;
      }
      const sent = JSON.parse(text);
      this.answer.textContent = `sent ${sent.action} (request ${sent.seq})`;
      this.answer.className = "";
    } catch (error) {
      this.answer.textContent = `not sent: ${error}`;
      this.answer.className = "bad";
    }
  }

  update(frame) {
    const n = frame.vehicles.length;
    const text = `for ${whom(this.selection(), n)}`;
    if (this.whom.textContent !== text) this.whom.textContent = text;
    const actions = frame.actions || [];
    const key = actions.map((a) => `${a.seq}:${a.summary}`).join("|");
    if (key === this.outcomes.dataset.key) return;
    this.outcomes.dataset.key = key;
    this.outcomes.replaceChildren();
    for (const a of [...actions].reverse()) {
      const li = document.createElement("li");
      li.dataset.seq = a.seq;
      li.dataset.origin = a.origin;
      li.textContent = `#${a.seq} ${a.summary}`;
      const failed = Object.values(a.outcomes).some((o) => !o.done);
      li.className = failed ? "bad" : Object.keys(a.outcomes).length === a.addressed.length ? "good" : "";
      this.outcomes.append(li);
    }
  }
}
