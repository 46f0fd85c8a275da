// The grid under the map: lines at a round step across what is in view, about
// one every SPACING pixels, with their values along the bottom and left edges,
// and the world's square when the session has one that holds the data.

const SVG = "http://www.w3.org/2000/svg";
const SPACING = 90; // px between grid lines, at least

// The smallest of 1, 2, 5 times a power of ten that is at least `rough`.
export function roundStep(rough) {
  const power = 10 ** Math.floor(Math.log10(rough));
  return [1, 2, 5, 10].map((m) => m * power).find((step) => step >= rough * (1 - 1e-9));
}

const tick = (value, step) => value.toFixed(Math.max(0, -Math.floor(Math.log10(step) + 1e-9)));

function text(parent, value, attributes) {
  const node = document.createElementNS(SVG, "text");
  for (const [key, v] of Object.entries(attributes)) node.setAttribute(key, v);
  node.textContent = value;
  parent.append(node);
}

// group: the <g> to fill; [x0, y0, x1, y1]: the world in view; unit: world units per pixel;
// world: the square's side, or null for none.
export function drawGrid(group, [x0, y0, x1, y1], unit, world) {
  const step = roundStep(SPACING * unit);
  const lines = [];
  const first = (low) => Math.ceil(low / step) * step;
  for (let x = first(x0); x <= x1; x += step) lines.push(`M${x} ${-y1}V${-y0}`);
  for (let y = first(y0); y <= y1; y += step) lines.push(`M${x0} ${-y}H${x1}`);
  group.replaceChildren();
  const path = document.createElementNS(SVG, "path");
  path.setAttribute("class", "gridlines");
  path.setAttribute("d", lines.join(""));
  group.append(path);
  if (world) {
    const square = document.createElementNS(SVG, "rect");
    for (const [key, v] of Object.entries({ class: "world", x: 0, y: -world, width: world, height: world }))
      square.setAttribute(key, v);
    group.append(square);
  }
  const font = 11 * unit;
  group.dataset.step = step;
  for (let x = first(x0); x <= x1; x += step)
    text(group, tick(x, step), { class: "tick", x: x + 3 * unit, y: -y0 - 4 * unit, "font-size": font });
  for (let y = first(y0); y <= y1; y += step)
    text(group, tick(y, step), { class: "tick", x: x0 + 3 * unit, y: -y - 3 * unit, "font-size": font });
}
