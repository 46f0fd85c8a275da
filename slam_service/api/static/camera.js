// Which part of the world the map shows, and at what scale.
//
// The SVG is drawn in world units at (x, -y) (y up, as in the notebook's
// plots); the camera sets its viewBox to the element's own aspect, so that one
// scale (pixels per world unit) holds both ways and a pixel maps to a point
// exactly. The wheel zooms about the pointer, a drag pans, fit() shows the data
// box again. Until the user zooms or pans, the view follows the data: every
// new box is fitted. While the view moves, the SVG has the class "moving"
// (until SETTLE_MS after the last wheel or drag event), for the map to leave
// out what is too costly to repaint on every frame.

const ZOOM_PER_WHEEL_PIXEL = 0.0015; // a wheel notch (100 px) zooms by e^0.15, 16%
const PIXELS_PER = [1, 16, 400]; // a wheel's deltaY in pixels, lines (Firefox) or pages
const MARGIN = 0.06; // of the box's larger side, around a fitted box
const ZOOM_OUT = 4; // at most this much wider than the fitted view (beyond, the marks pile up into a blot)
const ZOOM_IN = 1e5; // and at most this much narrower
const SETTLE_MS = 250;

export class Camera {
  // onChange(): after every change of view, to lay out what depends on the scale.
  constructor(svg, onChange) {
    this.svg = svg;
    this.onChange = onChange;
    this.box = [0, 0, 1, 1]; // [x0, y0, x1, y1] in world units: what fit() shows
    this.following = true;
    this.center = [0.5, -0.5]; // in SVG units (x, -y)
    this.scale = 1; // pixels per world unit
    this.settling = 0; // the timer that ends "moving"
    svg.addEventListener("wheel", (event) => this.wheel(event), { passive: false });
    svg.addEventListener("pointerdown", (event) => this.drag(event));
    new ResizeObserver(() => (this.following ? this.fit() : this.apply())).observe(svg);
  }

  // The element's drawing area in pixels (inside its border), fractions included: the map's height is what the
  // page's layout leaves it, and a rounded size would put the viewBox a fraction of a pixel off.
  size() {
    const box = this.svg.getBoundingClientRect();
    const { clientLeft: left, clientTop: top } = this.svg; // the border's widths
    return [Math.max(box.width - 2 * left, 1), Math.max(box.height - 2 * top, 1)];
  }

  fittedScale() {
    const [x0, y0, x1, y1] = this.box;
    const side = Math.max(x1 - x0, y1 - y0) || 1; // one point alone: a box of 1 around it
    const [width, height] = this.size();
    const pad = 2 * MARGIN * side;
    return Math.min(width / (x1 - x0 + pad), height / (y1 - y0 + pad));
  }

  // A new data box: fitted while following, else kept for the next fit().
  show(box) {
    this.box = box;
    if (this.following) this.fit();
    else this.apply();
  }

  fit() {
    const [x0, y0, x1, y1] = this.box;
    this.following = true;
    this.scale = this.fittedScale();
    this.center = [(x0 + x1) / 2, -(y0 + y1) / 2];
    this.apply();
  }

  apply() {
    const [width, height] = this.size();
    const [u, v] = this.center;
    const [w, h] = [width / this.scale, height / this.scale];
    this.svg.setAttribute("viewBox", `${u - w / 2} ${v - h / 2} ${w} ${h}`);
    // Marks and labels keep their size in pixels: CSS scales them by this.
    this.svg.style.setProperty("--px", String(1 / this.scale));
    this.svg.dataset.view = this.following ? "fit" : "free";
    this.onChange();
  }

  moved() {
    this.following = false;
    this.svg.classList.add("moving");
    clearTimeout(this.settling);
    this.settling = setTimeout(() => this.svg.classList.remove("moving"), SETTLE_MS);
    this.apply();
  }

  // The world point under pixel (px, py) of the element.
  toWorld(px, py) {
    const [width, height] = this.size();
    return [this.center[0] + (px - width / 2) / this.scale, -(this.center[1] + (py - height / 2) / this.scale)];
  }

  toScreen(x, y) {
    const [width, height] = this.size();
    return [(x - this.center[0]) * this.scale + width / 2, (-y - this.center[1]) * this.scale + height / 2];
  }

  // The world box in view: [x0, y0, x1, y1].
  visible() {
    const [width, height] = this.size();
    const [x0, y1] = this.toWorld(0, 0);
    const [x1, y0] = this.toWorld(width, height);
    return [x0, y0, x1, y1];
  }

  pixel(event) {
    const rect = this.svg.getBoundingClientRect();
    return [event.clientX - rect.left - this.svg.clientLeft, event.clientY - rect.top - this.svg.clientTop];
  }

  wheel(event) {
    event.preventDefault();
    const [px, py] = this.pixel(event);
    const [x, y] = this.toWorld(px, py);
    const fitted = this.fittedScale();
    const wanted = this.scale * Math.exp(-event.deltaY * PIXELS_PER[event.deltaMode] * ZOOM_PER_WHEEL_PIXEL);
    this.scale = Math.min(Math.max(wanted, fitted / ZOOM_OUT), fitted * ZOOM_IN);
    const [width, height] = this.size();
    // The point under the pointer stays there.
    this.center = [x - (px - width / 2) / this.scale, -y - (py - height / 2) / this.scale];
    this.moved();
  }

  drag(event) {
    if (event.button !== 0) return;
    const start = this.pixel(event);
    const from = [...this.center];
    this.svg.setPointerCapture(event.pointerId);
    const move = (moved) => {
      const [px, py] = this.pixel(moved);
      this.center = [from[0] - (px - start[0]) / this.scale, from[1] - (py - start[1]) / this.scale];
      this.moved();
    };
    const end = () => {
      this.svg.removeEventListener("pointermove", move);
      this.svg.removeEventListener("pointerup", end);
      this.svg.removeEventListener("pointercancel", end);
    };
    this.svg.addEventListener("pointermove", move);
    this.svg.addEventListener("pointerup", end);
    this.svg.addEventListener("pointercancel", end);
  }
}
