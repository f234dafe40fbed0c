// Replay of a flight folder: the page drives the time (slider, play, speed) and asks the
// server for the frame at each time (/api/frame?t=T), drawn as a live frame would be.
const JUMP = 2; // s: a seek backwards or further than this starts the trails again

export class Replay {
  constructor(app, replay, hz) {
    this.app = app;
    this.start = replay.start;
    this.end = replay.end;
    this.t = replay.start;
    this.shown = null; // the time of the frame on the page
    this.playing = false;
    this.speed = 1;
    this.pending = false;
    document.getElementById("replay").hidden = false;
    this.slider = document.getElementById("slider");
    this.slider.max = String(this.end - this.start);
    this.slider.addEventListener("input", () => this.seek(this.start + Number(this.slider.value)));
    this.button = document.getElementById("play");
    this.button.addEventListener("click", () => this.setPlaying(!this.playing));
    const speed = document.getElementById("speed");
    speed.addEventListener("change", () => { this.speed = Number(speed.value); });
    const connection = document.getElementById("connection");
    connection.textContent = `replay of ${replay.folder}`;
    connection.className = "warn";
    this.last = performance.now();
    setInterval(() => this.tick(), 1000 / hz);
    this.fetchFrame();
  }

  seek(t) {
    this.t = Math.min(Math.max(t, this.start), this.end);
    this.fetchFrame();
  }

  setPlaying(on) {
    if (on && this.t >= this.end) this.t = this.start;
    this.playing = on;
    this.button.textContent = on ? "pause" : "play";
  }

  tick() {
    const now = performance.now();
    if (this.playing) {
      this.t = Math.min(this.t + ((now - this.last) / 1000) * this.speed, this.end);
      if (this.t >= this.end) this.setPlaying(false);
    }
    this.last = now;
    if (this.t !== this.shown) this.fetchFrame();
  }

  // One request at a time; the next tick asks for the time reached meanwhile.
  async fetchFrame() {
    if (this.pending) return;
    this.pending = true;
    const t = this.t;
    try {
      const response = await fetch(`/api/frame?t=${t}`);
      if (!response.ok) return;
      const frame = await response.json();
      if (this.shown === null || t < this.shown || t - this.shown > JUMP) this.app.plan.resetTrails();
      this.shown = t;
      this.slider.value = String(t - this.start);
      document.getElementById("replay-time").textContent =
        `${(t - this.start).toFixed(1)} / ${(this.end - this.start).toFixed(1)} s`;
      this.app.update(frame);
    } finally {
      this.pending = false;
    }
  }
}
