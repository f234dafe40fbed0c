// Small SVG and number helpers shared by the views and the panels.
const NS = "http://www.w3.org/2000/svg";

export function el(parent, tag, attrs = {}, cls = "") {
  const node = document.createElementNS(NS, tag);
  if (cls) node.setAttribute("class", cls);
  set(node, attrs);
  parent.appendChild(node);
  return node;
}

export function set(node, attrs) {
  for (const [key, value] of Object.entries(attrs)) node.setAttribute(key, value);
  return node;
}

export function clear(node) {
  while (node.firstChild) node.removeChild(node.firstChild);
}

// Children of `parent` kept by key: `sync(keys)` makes one per key (with `make(key)`),
// removes those whose key is gone, and returns key -> node.
export class Keyed {
  constructor(parent, make) {
    this.parent = parent;
    this.make = make;
    this.nodes = new Map();
  }

  sync(keys) {
    const wanted = new Set(keys);
    for (const [key, node] of this.nodes) {
      if (!wanted.has(key)) {
        node.remove();
        this.nodes.delete(key);
      }
    }
    for (const key of keys) {
      if (!this.nodes.has(key)) this.nodes.set(key, this.make(key));
    }
    return this.nodes;
  }
}

// The agents' statuses in the legend's colour classes.
const STATUS_CLASS = {
  flying: "flying", staging: "staging", holding: "holding", "taking-off": "moving",
  landing: "moving", "link-lost": "alarm", override: "alarm",
};

export function statusClass(status) {
  return STATUS_CLASS[status] || "idle";
}

export function statusColour(status) {
  return `var(--${statusClass(status)})`;
}

export function fixed(value, digits = 1, unit = "") {
  if (value === null || value === undefined || !Number.isFinite(value)) return "-";
  return `${value.toFixed(digits)}${unit}`;
}

export function utc(t) {
  return new Date(t * 1000).toISOString().slice(11, 21);
}

// A round grid step (1, 2 or 5 times a power of ten) near `target`.
export function niceStep(target) {
  const power = 10 ** Math.floor(Math.log10(target));
  const unit = target / power;
  return power * (unit < 1.5 ? 1 : unit < 3.5 ? 2 : unit < 7.5 ? 5 : 10);
}
