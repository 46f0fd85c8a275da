// Thinning by screen space: what is drawn at a fixed size in pixels is kept
// only where it has room, so zooming out never piles labels or marks into an
// unreadable cluster, and zooming in brings them back.

// Keeps each box [left, top, right, bottom] (pixels) that overlaps neither an
// obstacle nor a box kept before it, in the order given; returns which were
// kept. A hash of cells the size of a typical box makes it linear in the boxes.
export function separated(boxes, obstacles = [], cell = 48) {
  const taken = new Map(); // cell key -> the obstacles and kept boxes touching it
  const cells = ([left, top, right, bottom]) => {
    const keys = [];
    for (let i = Math.floor(left / cell); i <= Math.floor(right / cell); i++)
      for (let j = Math.floor(top / cell); j <= Math.floor(bottom / cell); j++) keys.push(`${i},${j}`);
    return keys;
  };
  const overlap = (a, b) => a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
  const take = (box, keys) => keys.forEach((key) => taken.set(key, [...(taken.get(key) ?? []), box]));
  for (const box of obstacles) take(box, cells(box));
  return boxes.map((box) => {
    const keys = cells(box);
    if (keys.some((key) => taken.get(key)?.some((kept) => overlap(box, kept)))) return false;
    take(box, keys);
    return true;
  });
}

// Of points [px, py] in pixels, the indices of the first one in each square of `spacing` pixels.
export function onePerCell(points, spacing) {
  const seen = new Set();
  const kept = [];
  points.forEach(([px, py], index) => {
    const key = `${Math.floor(px / spacing)},${Math.floor(py / spacing)}`;
    if (seen.has(key)) return;
    seen.add(key);
    kept.push(index);
  });
  return kept;
}
