// The map as SVG in world units: the world's grid, the trajectory as one path,
// each landmark as a purple x with its id and 95% ellipse, the newest pose as a
// red o with its 95% ellipse (the notebook's colours). y points up, as in the
// notebook's plots, so every point is drawn at (x, -y).

const SVG = "http://www.w3.org/2000/svg";
// 95% of a 2-D Gaussian lies within this squared Mahalanobis distance (χ², 2 dof).
const CHI2_95 = 5.991464547107979;
const RECENT = 50; // poses drawn bold at the trajectory's end, to see where the robot is going

const pathThrough = (points) => "M" + points.map(([x, y]) => `${x.toFixed(2)} ${(-y).toFixed(2)}`).join("L");

function element(name, attributes = {}, parent = null) {
  const node = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, value);
  parent?.append(node);
  return node;
}

// The 95% ellipse of a 2x2 covariance [[a, b], [b, c]]: radii and rotation (degrees, y up).
function ellipse95([[a, b], [, c]]) {
  const mean = (a + c) / 2;
  const spread = Math.hypot((a - c) / 2, b);
  const radius = (variance) => Math.sqrt(CHI2_95 * Math.max(variance, 0));
  return { rx: radius(mean + spread), ry: radius(mean - spread), degrees: (Math.atan2(2 * b, a - c) * 90) / Math.PI };
}

function placeEllipse(node, [x, y], covariance) {
  const { rx, ry, degrees } = ellipse95(covariance);
  // Drawn at (x, -y): the flip turns a rotation of θ into one of -θ.
  for (const [key, value] of Object.entries({ cx: x, cy: -y, rx, ry, transform: `rotate(${-degrees} ${x} ${-y})` }))
    node.setAttribute(key, value);
}

// A round step giving about ten grid lines across the world.
function gridStep(size) {
  const rough = size / 10;
  const power = 10 ** Math.floor(Math.log10(rough));
  return [1, 2, 5, 10].map((m) => m * power).find((step) => step >= rough * 0.99);
}

export class MapView {
  constructor(svg, worldSize) {
    this.svg = svg;
    this.worldSize = worldSize;
    this.box = [0, 0, worldSize, worldSize]; // only grows, so the view never jumps back and forth
    this.landmarks = new Map(); // id -> its <g>
    this.trajectory = svg.querySelector("#trajectory");
    this.recent = svg.querySelector("#recent");
    this.layer = svg.querySelector("#landmarks");
    this.robot = svg.querySelector("#robot");
    this.drawGrid();
  }

  unit() {
    return Math.max(this.box[2] - this.box[0], this.box[3] - this.box[1]) / 100;
  }

  drawGrid() {
    const grid = this.svg.querySelector("#grid");
    const size = this.worldSize;
    const step = gridStep(size);
    const lines = [];
    for (let v = 0; v <= size + step / 2; v += step) {
      const at = Math.min(v, size);
      lines.push(`M${at} 0V${-size}`, `M0 ${-at}H${size}`);
    }
    const font = this.unit() * 2.2;
    grid.replaceChildren(
      element("path", { class: "gridlines", d: lines.join("") }),
      element("rect", { class: "world", x: 0, y: -size, width: size, height: size }),
      element("text", { class: "tick", x: 0, y: font * 1.3, "font-size": font }),
      element("text", { class: "tick", x: size, y: font * 1.3, "font-size": font, "text-anchor": "end" }),
      element("text", { class: "tick", x: -font * 0.4, y: -size, "font-size": font, "text-anchor": "end" }),
    );
    const [origin, right, top] = grid.querySelectorAll("text");
    origin.textContent = "0";
    right.textContent = top.textContent = String(size);
  }

  // Grow the view to hold every point, with a margin.
  fit(points) {
    let [x0, y0, x1, y1] = this.box;
    for (const [x, y] of points) {
      x0 = Math.min(x0, x);
      y0 = Math.min(y0, y);
      x1 = Math.max(x1, x);
      y1 = Math.max(y1, y);
    }
    if (x0 < this.box[0] || y0 < this.box[1] || x1 > this.box[2] || y1 > this.box[3]) {
      this.box = [x0, y0, x1, y1];
      this.drawGrid();
    }
    const pad = 0.06 * Math.max(x1 - x0, y1 - y0);
    this.svg.setAttribute("viewBox", `${x0 - pad} ${-y1 - pad} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`);
  }

  draw({ poses, landmarks, covariance }) {
    this.fit([...poses, ...Object.values(landmarks)]);
    this.trajectory.setAttribute("d", pathThrough(poses));
    this.trajectory.dataset.poses = poses.length;
    // Thousands of overlapping segments read as a density when each is faint.
    this.trajectory.style.strokeOpacity = Math.min(0.55, 12 / Math.sqrt(poses.length));
    this.recent.setAttribute("d", pathThrough(poses.slice(-RECENT)));
    const u = this.unit();
    for (const [id, position] of Object.entries(landmarks)) this.drawLandmark(id, position, covariance.landmarks[id], u);
    const [x, y] = poses[poses.length - 1];
    placeEllipse(this.robot.querySelector("ellipse"), [x, y], covariance.pose);
    const mark = this.robot.querySelector("circle");
    for (const [key, value] of Object.entries({ cx: x, cy: -y, r: u * 1.2 })) mark.setAttribute(key, value);
    this.robot.dataset.pose = `${x} ${y}`;
  }

  drawLandmark(id, [x, y], covariance, u) {
    let group = this.landmarks.get(id);
    if (!group) {
      group = element("g", { class: "landmark" }, this.layer);
      group.dataset.landmark = id;
      element("ellipse", {}, group);
      element("path", { class: "x" }, group);
      element("text", {}, group).textContent = id;
      element("title", {}, group);
      this.landmarks.set(id, group);
    }
    const [ring, cross, label, title] = group.children;
    placeEllipse(ring, [x, y], covariance);
    const s = u * 1.2;
    cross.setAttribute("d", `M${x - s} ${-y - s}L${x + s} ${-y + s}M${x - s} ${-y + s}L${x + s} ${-y - s}`);
    for (const [key, value] of Object.entries({ x: x + s * 1.3, y: -y - s * 1.3, "font-size": u * 2.4 }))
      label.setAttribute(key, value);
    title.textContent = `landmark ${id}: (${x.toFixed(2)}, ${y.toFixed(2)}), σ = ${Math.sqrt(covariance[0][0]).toFixed(3)}`;
  }
}
