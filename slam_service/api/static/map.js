// The map as SVG in world units: the trajectory as one path, each landmark as
// a purple x with its id and 95% ellipse, the newest pose as a red o (an arrow
// along its heading in an SE(2) session) with its 95% ellipse, the notebook's
// colours. SE(2) sessions add headings along the trajectory and loop closures.
// y points up, as in the notebook's plots, so every point is drawn at (x, -y).
//
// Marks and labels are drawn in pixels (CSS scales them by --px, which the
// camera sets), so they keep their size as the view zooms; what they would
// pile up into is thinned in screen space on every change of view.
import { Camera } from "./camera.js";
import { drawGrid } from "./grid.js";
import { onePerCell, separated } from "./thin.js";

const SVG = "http://www.w3.org/2000/svg";
// 95% of a 2-D Gaussian lies within this squared Mahalanobis distance (χ², 2 dof).
const CHI2_95 = 5.991464547107979;
const RECENT = 50; // poses drawn bold at the trajectory's end, to see where the robot is going
const WORLD_SLACK = 0.1; // of the world's side: data this far beyond it still belongs to it
const WHILE_MOVING = 1500; // poses at most in the trajectory drawn while the view moves (every k-th)
// px: a label's offset from its mark; its box around the baseline (11 px type); a character's width until measured
const LABEL = { dx: 7, dy: -7, ascent: 10.5, descent: 3, char: 7.2 };
const CROSS = 6.5; // px: half the side of a landmark's x, its stroke included
const HEADING_SPACING = 30; // px: one heading mark in each square this size
const HEADING = { length: 11, head: 3.5 }; // px

const pathThrough = (points) => "M" + points.map(([x, y]) => `${x.toFixed(3)} ${(-y).toFixed(3)}`).join("L");

function element(name, attributes = {}, parent = null) {
  const node = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, value);
  parent?.append(node);
  return node;
}

// The 95% ellipse of the xy block [[a, b], [b, c]] of a covariance: radii (rx >= ry) and rotation (degrees, y up).
export function ellipse95([[a, b], [, c]]) {
  const mean = (a + c) / 2;
  const spread = Math.hypot((a - c) / 2, b);
  const radius = (variance) => Math.sqrt(CHI2_95 * Math.max(variance, 0));
  return { rx: radius(mean + spread), ry: radius(mean - spread), degrees: (Math.atan2(2 * b, a - c) * 90) / Math.PI };
}

// span: the larger side of the map's data box. An ellipse whose smaller diameter is above it covers the whole
// map: it is drawn as its outline only (class unbounded), not as a tint over everything.
function placeEllipse(node, [x, y], covariance, span) {
  const { rx, ry, degrees } = ellipse95(covariance);
  // Drawn at (x, -y): the flip turns a rotation of θ into one of -θ.
  for (const [key, value] of Object.entries({ cx: x, cy: -y, rx, ry, transform: `rotate(${-degrees} ${x} ${-y})` }))
    node.setAttribute(key, value);
  node.classList.toggle("unbounded", 2 * ry > span);
}

// A mark drawn in pixels at a world point: <g transform=translate(x, -y) rotate><g class=glyph>…
function anchor(parent) {
  const at = element("g", { class: "at" }, parent);
  return [at, element("g", { class: "glyph" }, at)];
}

const place = (at, x, y, theta = 0) =>
  at.setAttribute("transform", `translate(${x} ${-y}) rotate(${(-theta * 180) / Math.PI})`);

export class MapView {
  // worldSize: the side of the session's square world, or null; model: "point" or "se2".
  constructor(svg, { worldSize = null, model = "point" } = {}) {
    this.worldSize = worldSize ?? null;
    this.se2 = model === "se2";
    this.dataBox = null; // every point drawn so far; only grows, so a fitted view never jumps back and forth
    this.inWorld = false;
    this.poses = [];
    this.landmarks = new Map(); // id -> { group, label, position }, in the order first seen
    this.grid = svg.querySelector("#grid");
    this.trajectory = svg.querySelector("#trajectory");
    this.coarse = svg.querySelector("#trajectory-coarse");
    this.recent = svg.querySelector("#recent");
    this.headings = svg.querySelector("#headings");
    this.loopClosures = svg.querySelector("#loop-closures");
    this.rejectedClosures = svg.querySelector("#rejected-closures");
    this.rejectedSightings = svg.querySelector("#rejected-sightings");
    this.layer = svg.querySelector("#landmarks");
    this.robot = svg.querySelector("#robot");
    const [at, glyph] = anchor(this.robot);
    this.robotAt = at;
    element(this.se2 ? "path" : "circle", this.se2 ? { d: "M12 0L-7 6.5L-3.5 0L-7 -6.5Z" } : { r: 6 }, glyph);
    this.camera = new Camera(svg, () => this.layout());
  }

  // What "fit" shows: the world's square (and what strays a little beyond it: estimates of poses at its
  // edge do) while it holds the data, else the data's own box.
  frame(points) {
    const box = this.dataBox ?? [Infinity, Infinity, -Infinity, -Infinity];
    for (const [x, y] of points) {
      box[0] = Math.min(box[0], x);
      box[1] = Math.min(box[1], y);
      box[2] = Math.max(box[2], x);
      box[3] = Math.max(box[3], y);
    }
    this.dataBox = box;
    const w = this.worldSize;
    const [low, high] = [-WORLD_SLACK * w, (1 + WORLD_SLACK) * w];
    this.inWorld = w !== null && box[0] >= low && box[1] >= low && box[2] <= high && box[3] <= high;
    if (!this.inWorld) return [...box];
    return [Math.min(0, box[0]), Math.min(0, box[1]), Math.max(w, box[2]), Math.max(w, box[3])];
  }

  // outliers: the factors the session judges outliers ({loop_closures, measurements}), where it decides them.
  draw({ poses, landmarks, covariance, loop_closures: loopClosures = [], outliers = null }) {
    this.poses = poses;
    this.trajectory.setAttribute("d", pathThrough(poses));
    this.trajectory.dataset.poses = poses.length;
    const every = Math.ceil(poses.length / WHILE_MOVING);
    this.coarse.setAttribute("d", pathThrough(poses.filter((_, k) => k % every === 0 || k === poses.length - 1)));
    this.recent.setAttribute("d", pathThrough(poses.slice(-RECENT)));
    if (this.se2) {
      this.drawLoopClosures(loopClosures, outliers?.loop_closures ?? []);
      this.drawRejectedSightings(outliers?.measurements ?? [], landmarks);
    }
    const view = this.frame([...poses, ...Object.values(landmarks)]);
    for (const [id, position] of Object.entries(landmarks)) this.drawLandmark(id, position, covariance.landmarks[id]);
    const [x, y, theta = 0] = poses[poses.length - 1];
    placeEllipse(this.robot.querySelector("ellipse"), [x, y], covariance.pose, this.span());
    place(this.robotAt, x, y, theta);
    this.robot.dataset.pose = (this.se2 ? [x, y, theta] : [x, y]).join(" ");
    this.camera.show(view);
  }

  // The larger side of the box of every point drawn so far (world units).
  span() {
    const [left, bottom, right, top] = this.dataBox;
    return Math.max(right - left, top - bottom);
  }

  // The loop closures judged outliers apart from the others: each rejected [j, k] takes one of the pairs [j, k].
  drawLoopClosures(pairs, rejected) {
    const at = (k) => `${this.poses[k][0].toFixed(3)} ${(-this.poses[k][1]).toFixed(3)}`;
    const left = new Map();
    for (const [j, k] of rejected) left.set(`${j} ${k}`, (left.get(`${j} ${k}`) ?? 0) + 1);
    const kept = pairs.filter(([j, k]) => {
      const n = left.get(`${j} ${k}`) ?? 0;
      if (n > 0) left.set(`${j} ${k}`, n - 1);
      return n === 0;
    });
    const segments = (list) => list.map(([j, k]) => `M${at(j)}L${at(k)}`).join("");
    this.loopClosures.setAttribute("d", segments(kept));
    this.loopClosures.dataset.count = kept.length;
    this.rejectedClosures.setAttribute("d", segments(rejected));
    this.rejectedClosures.dataset.count = rejected.length;
  }

  // Each rejected sighting [k, id]: from pose k to the landmark it named.
  drawRejectedSightings(sightings, landmarks) {
    const drawn = sightings.filter(([k, id]) => this.poses[k] && landmarks[id]);
    const at = ([x, y]) => `${x.toFixed(3)} ${(-y).toFixed(3)}`;
    this.rejectedSightings.setAttribute("d", drawn.map(([k, id]) => `M${at(this.poses[k])}L${at(landmarks[id])}`).join(""));
    this.rejectedSightings.dataset.count = drawn.length;
  }

  drawLandmark(id, [x, y], covariance) {
    let mark = this.landmarks.get(id);
    if (!mark) {
      const madeUp = id.startsWith("~"); // the service's own id: a sighting without one made it
      const group = element("g", { class: madeUp ? "landmark made-up" : "landmark" }, this.layer);
      group.dataset.landmark = id;
      element("ellipse", {}, group);
      const [at, glyph] = anchor(group);
      element("path", { class: "x", d: "M-5 -5L5 5M-5 5L5 -5" }, glyph);
      if (madeUp) element("circle", { class: "ring", r: 8 }, glyph);
      const label = element("text", { x: LABEL.dx, y: LABEL.dy }, glyph);
      label.textContent = id;
      element("title", {}, group);
      mark = { group, at, label };
      this.landmarks.set(id, mark);
    }
    mark.position = [x, y];
    placeEllipse(mark.group.querySelector("ellipse"), [x, y], covariance, this.span());
    place(mark.at, x, y);
    const kind = id.startsWith("~") ? "landmark made up by the service" : "landmark";
    mark.group.querySelector("title").textContent =
      `${kind} ${id}: (${x.toFixed(2)}, ${y.toFixed(2)}), σ = ${Math.sqrt(covariance[0][0]).toFixed(3)}`;
  }

  // Everything whose look depends on the view: the grid, which labels have room, the headings.
  layout() {
    const view = this.camera.visible();
    const unit = 1 / this.camera.scale;
    drawGrid(this.grid, view, unit, this.inWorld ? this.worldSize : null);
    this.thinLabels();
    if (this.se2) this.drawHeadings(view, unit);
  }

  // A label is shown where it covers no landmark's x and no label shown before it (in the order first seen).
  thinLabels() {
    const [width, height] = this.camera.size();
    const marks = [...this.landmarks.values()];
    const pixels = marks.map((mark) => this.camera.toScreen(...mark.position));
    const boxes = marks.map((mark, i) => {
      // Measured once, while shown (a new label is); all reads before any write, so one layout.
      mark.width ||= mark.label.getComputedTextLength() || LABEL.char * mark.label.textContent.length;
      const [left, baseline] = [pixels[i][0] + LABEL.dx, pixels[i][1] + LABEL.dy];
      return [left, baseline - LABEL.ascent, left + mark.width, baseline + LABEL.descent];
    });
    const onScreen = (box) => box[2] > 0 && box[0] < width && box[3] > 0 && box[1] < height;
    const crosses = pixels.map(([px, py]) => [px - CROSS, py - CROSS, px + CROSS, py + CROSS]).filter(onScreen);
    const kept = separated(boxes.filter(onScreen), crosses);
    let next = 0;
    let shown = 0;
    marks.forEach(({ label }, i) => {
      const show = onScreen(boxes[i]) && kept[next++];
      label.classList.toggle("thinned", !show);
      shown += show;
    });
    this.layer.dataset.labels = shown;
  }

  // One heading mark (a short arrow along θ) per square of the screen, the newest pose's first.
  drawHeadings([x0, y0, x1, y1], unit) {
    const inView = [];
    for (let k = this.poses.length - 2; k >= 0; k--) {
      const [x, y] = this.poses[k];
      if (x >= x0 && x <= x1 && y >= y0 && y <= y1) inView.push(k);
    }
    const kept = onePerCell(inView.map((k) => this.camera.toScreen(...this.poses[k])), HEADING_SPACING);
    const [length, head] = [HEADING.length * unit, HEADING.head * unit];
    const arrows = kept.map((i) => {
      const [x, y, theta] = this.poses[inView[i]];
      const [c, s] = [Math.cos(theta), Math.sin(theta)];
      const [tx, ty] = [x + length * c, y + length * s];
      const back = (side) => `${tx - head * (c - side * s)} ${-(ty - head * (s + side * c))}`;
      return `M${x} ${-y}L${tx} ${-ty}M${back(1)}L${tx} ${-ty}L${back(-1)}`;
    });
    this.headings.setAttribute("d", arrows.join(""));
    this.headings.dataset.count = arrows.length;
  }
}
