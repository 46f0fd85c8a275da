// GET /sessions/{id}/view: the session's map, following it live by polling.
//
// Every step moves every past pose a little (the estimate is exact smoothing),
// so each redraw fetches the whole estimate. It is fetched only when the step
// count changed, and the wait between fetches grows with what a fetch costs, so
// that a viewer of a long session does not hold up the robot's own steps.
import { getJSON } from "./api.js";
import { heatmap } from "./heatmap.js";
import { MapView } from "./map.js";

const POLL_MS = 500;
const COST_FACTOR = 4; // wait at least this many times the last fetch's duration

const id = decodeURIComponent(location.pathname.match(/sessions\/([^/]+)\/view$/)[1]);
const base = `sessions/${encodeURIComponent(id)}`;
const status = document.getElementById("status");
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

function showStats(estimate, fetchMs, drawMs) {
  const [x, y, theta] = estimate.poses[estimate.poses.length - 1];
  const [sx, sy] = [0, 1].map((i) => Math.sqrt(estimate.covariance.pose[i][i]));
  const rows = {
    steps: estimate.steps,
    poses: estimate.poses.length,
    landmarks: Object.keys(estimate.landmarks).length,
    ...(estimate.loop_closures && { "loop closures": estimate.loop_closures.length }),
    "newest pose": theta === undefined
      ? `(${x.toFixed(2)}, ${y.toFixed(2)})`
      : `(${x.toFixed(2)}, ${y.toFixed(2)}), θ ${((theta * 180) / Math.PI).toFixed(1)}°`,
    "its σ": theta === undefined
      ? sx.toFixed(3)
      : `x ${sx.toFixed(3)}, y ${sy.toFixed(3)}, θ ${((Math.sqrt(estimate.covariance.pose[2][2]) * 180) / Math.PI).toFixed(2)}°`,
    refresh: `fetched in ${fetchMs.toFixed(0)} ms, drawn in ${drawMs.toFixed(0)} ms`,
  };
  document.getElementById("stats").replaceChildren(
    ...Object.entries(rows).flatMap(([name, value]) => {
      const [dt, dd] = [document.createElement("dt"), document.createElement("dd")];
      dt.textContent = name;
      dd.textContent = value;
      return [dt, dd];
    }),
  );
}

// The names of a pose's variables in Ω, per model.
const POSE_VARIABLES = { point: ["x", "y"], se2: ["x", "y", "θ"] };

// Ω and ξ, while the service still serves them dense; false once it is too large (it only grows)
// or when it serves none for this session.
async function showInformation(model) {
  const section = document.getElementById("information");
  try {
    const { omega, xi, landmark_ids } = await getJSON(`${base}/information`);
    const variables = POSE_VARIABLES[model];
    const poses = (omega.length - 2 * landmark_ids.length) / variables.length;
    const names = [
      ...Array.from({ length: poses }, (_, k) => variables.map((v) => `${v}${k}`)),
      ...landmark_ids.map((l) => [`L${l}x`, `L${l}y`]),
    ].flat();
    heatmap(document.getElementById("omega"), omega, names, names);
    heatmap(document.getElementById("xi"), xi.map((v) => [v]), names, ["ξ"]);
    const order = [0, 1].flatMap((k) => variables.map((v) => `${v}${k}`)).join(", ");
    section.querySelector(".note").textContent = `${names.length} variables in the notebook’s order: ${order}, …, then the landmarks.`;
    section.hidden = false;
    return true;
  } catch (error) {
    if (![404, 413, 422].includes(error.status)) throw error; // 404, 422: none for this session's model
    section.querySelector(".note").textContent = `Not drawn: ${error.detail}.`;
    section.querySelector(".heatmaps").hidden = true;
    section.hidden = false;
    return false;
  }
}

async function follow() {
  const session = await getJSON(base);
  document.getElementById("title").textContent = session.name ?? id;
  document.title = `slam-service: ${session.name ?? id}`;
  const model = session.model ?? "point";
  const svg = document.getElementById("map");
  const map = new MapView(svg, { worldSize: session.world_size, model });
  document.getElementById("fit").onclick = () => map.camera.fit();
  svg.addEventListener("dblclick", () => map.camera.fit());
  for (const item of document.querySelectorAll(".legend .point, .legend .se2"))
    item.hidden = !item.classList.contains(model);
  const loops = document.getElementById("loops-toggle");
  loops.hidden = model !== "se2";
  loops.querySelector("input").onchange = (event) =>
    svg.querySelector("#loop-closures").toggleAttribute("hidden", !event.target.checked); // an SVG element has no .hidden
  let drawn = -1;
  let wait = POLL_MS;
  let dense = true;
  for (;;) {
    try {
      const { counts } = drawn < 0 ? session : await getJSON(base);
      if (counts.steps !== drawn) {
        const start = performance.now();
        const estimate = await getJSON(`${base}/estimate?covariance=true`);
        const fetched = performance.now();
        map.draw(estimate);
        const done = performance.now();
        drawn = estimate.steps;
        showStats(estimate, fetched - start, done - fetched);
        wait = Math.max(POLL_MS, COST_FACTOR * (done - start));
        if (dense) dense = await showInformation(model);
      }
      status.textContent = "live";
      status.className = "live";
    } catch (error) {
      if (error.status === 404) {
        status.textContent = "no such session (deleted?)";
        status.className = "error";
        return;
      }
      status.textContent = `cannot reach the service (${error.message}); retrying`;
      status.className = "error";
    }
    do await sleep(wait);
    while (document.hidden); // nobody looks: ask nothing
  }
}

follow().catch((error) => {
  status.textContent = error.status === 404 ? "no such session" : `failed: ${error.message}`;
  status.className = "error";
});
