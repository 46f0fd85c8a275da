// Ω and ξ as annotated heatmaps, like the notebook's: one cell per entry,
// red above zero, blue below, white at zero, each with its value when the
// cells are big enough to read.

const ANNOTATED_CELL = 21; // px; cells this size carry their value
const MAX_WIDTH = 900; // px; larger matrices get smaller cells, without values
const ANNOTATE_UP_TO = 60; // entries per side

function colour(t) {
  // t in [-1, 1] -> white towards red (t > 0) or blue (t < 0)
  const [r, g, b] = t >= 0 ? [178, 24, 43] : [33, 102, 172];
  const a = Math.min(Math.abs(t), 1);
  return `rgb(${255 + (r - 255) * a}, ${255 + (g - 255) * a}, ${255 + (b - 255) * a})`;
}

function label(value) {
  return String(Number(value.toPrecision(3)));
}

// rows: a list of equal-length rows of numbers; labels name the rows (and, if given, the columns).
export function heatmap(canvas, rows, rowLabels, columnLabels = []) {
  const side = Math.max(rows.length, rows[0].length);
  const annotated = side <= ANNOTATE_UP_TO;
  const cell = annotated ? ANNOTATED_CELL : Math.max(1, Math.floor(MAX_WIDTH / side));
  const margin = annotated ? 40 : 0; // room for the variables' names
  const across = rows[0].length === 1 ? 2 * cell : cell; // one column (ξ): room for longer numbers
  const width = margin + across * rows[0].length;
  const height = margin + cell * rows.length;
  const ratio = window.devicePixelRatio || 1;
  canvas.width = width * ratio;
  canvas.height = height * ratio;
  canvas.style.width = `${width}px`;
  canvas.style.height = `${height}px`;
  canvas.dataset.rows = rows.length;
  canvas.dataset.annotated = annotated;
  const ctx = canvas.getContext("2d");
  ctx.scale(ratio, ratio);
  ctx.clearRect(0, 0, width, height);
  const scale = rows.reduce((m, row) => row.reduce((n, v) => Math.max(n, Math.abs(v)), m), 0) || 1;
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  ctx.font = "9px system-ui, sans-serif";
  rows.forEach((row, i) =>
    row.forEach((value, j) => {
      const t = value / scale;
      ctx.fillStyle = colour(t);
      ctx.fillRect(margin + j * across, margin + i * cell, across, cell);
      if (annotated) {
        ctx.fillStyle = Math.abs(t) > 0.6 ? "white" : "#222";
        ctx.fillText(label(value), margin + (j + 0.5) * across, margin + (i + 0.5) * cell);
      }
    }),
  );
  if (!annotated) return;
  ctx.fillStyle = "#444";
  ctx.textAlign = "right";
  rowLabels.forEach((name, i) => ctx.fillText(name, margin - 4, margin + (i + 0.5) * cell));
  ctx.textAlign = "center";
  columnLabels.forEach((name, j) => ctx.fillText(name, margin + (j + 0.5) * across, margin - 10));
}
