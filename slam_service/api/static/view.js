// GET /sessions/{id}/view: the session's map, following it live.
//
// The service pushes what each step changes (its newest pose, the landmarks it
// sighted, its loop closures) over /sessions/{id}/follow, and the page draws it
// at once. Every step also moves every past pose a little (the estimate is
// smoothing), so the whole estimate is fetched again once the pushes pause, and
// at most every few seconds while they go on: the wait grows with what a fetch
// costs, so that a viewer of a long session does not hold up the robot's steps.
// Where the push cannot be had, the page polls the step count instead.
import { getJSON, socketProtocols, SOCKET_ROOT } from "./api.js";
import { heatmap } from "./heatmap.js";
import { ellipse95, MapView } from "./map.js";

const POLL_MS = 500;
const COST_FACTOR = 4; // wait at least this many times the last fetch's duration
const SETTLE_MS = 300; // pushes paused this long: fetch the whole estimate
const FETCH_EVERY_MS = 3000; // and at least this often while they go on

const id = decodeURIComponent(location.pathname.match(/sessions\/([^/]+)\/view$/)[1]);
const base = `sessions/${encodeURIComponent(id)}`;
const status = document.getElementById("status");
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

function showStats(estimate, fetchMs, drawMs, map) {
  const [x, y, theta] = estimate.poses[estimate.poses.length - 1];
  const [sx, sy] = [0, 1].map((i) => Math.sqrt(estimate.covariance.pose[i][i]));
  const rows = {
    steps: estimate.steps,
    poses: estimate.poses.length,
    landmarks: Object.keys(estimate.landmarks).length,
    ...(estimate.loop_closures && { "loop closures": estimate.loop_closures.length }),
    ...(estimate.outliers && {
      "rejected": `${estimate.outliers.loop_closures.length} loop closures, ${estimate.outliers.measurements.length} sightings`,
    }),
    ...(madeUp(estimate) && { "made up": `${madeUp(estimate)} landmarks` }),
    "newest pose": theta === undefined
      ? `(${x.toFixed(2)}, ${y.toFixed(2)})`
      : `(${x.toFixed(2)}, ${y.toFixed(2)}), θ ${((theta * 180) / Math.PI).toFixed(1)}°`,
    "its σ": theta === undefined
      ? sx.toFixed(3)
      : `x ${sx.toFixed(3)}, y ${sy.toFixed(3)}, θ ${((Math.sqrt(estimate.covariance.pose[2][2]) * 180) / Math.PI).toFixed(2)}°`,
    "its 95% ellipse": ellipseText(estimate.covariance.pose, map.span()),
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

// How many landmarks the service made up (ids ~k.i, for sightings without ids).
const madeUp = (estimate) => Object.keys(estimate.landmarks).filter((id) => id.startsWith("~")).length;

// The newest pose's 95% ellipse in words: its semi-axes, and whether it is wider than the map (then drawn as an
// outline only, which may lie wholly outside the view).
function ellipseText(covariance, span) {
  const { rx, ry } = ellipse95(covariance);
  const axes = `${rx.toFixed(2)} × ${ry.toFixed(2)}`;
  return 2 * ry > span ? `${axes}: wider than the whole map, drawn as an outline` : axes;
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
    if (![404, 409, 413, 422].includes(error.status)) throw error; // 409 (se2), 404, 422: none for this model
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
  const rejected = document.getElementById("rejected-toggle");
  rejected.querySelector("input").onchange = (event) => {
    for (const path of svg.querySelectorAll("#rejected-closures, #rejected-sightings"))
      path.toggleAttribute("hidden", !event.target.checked);
  };
  // What only some sessions have: outlier decisions (robust tls), landmarks the service made up.
  const showKinds = () => {
    const decides = model === "se2" && Boolean(estimate.outliers);
    rejected.hidden = !decides;
    for (const item of document.querySelectorAll(".legend .outliers")) item.hidden = !decides;
    document.querySelector(".legend .made-up").hidden = madeUp(estimate) === 0;
  };
  let estimate = null;
  let wait = POLL_MS;
  let dense = true;
  let fetching = null;
  let settle = null;
  let fetchedAt = 0;

  const refresh = async () => {
    const start = performance.now();
    const fresh = await getJSON(`${base}/estimate?covariance=true`);
    const fetched = performance.now();
    if (estimate && fresh.steps < estimate.steps) return; // pushes ran ahead of this fetch: keep them
    estimate = fresh;
    map.draw(estimate);
    showKinds();
    const done = performance.now();
    showStats(estimate, fetched - start, done - fetched, map);
    wait = Math.max(POLL_MS, COST_FACTOR * (done - start));
    fetchedAt = done;
    svg.dataset.fetched = estimate.steps; // the steps of the last whole estimate drawn (pushes draw ahead of it)
    if (dense) dense = await showInformation(model);
    status.textContent = "live";
    status.className = "live";
  };
  const refreshSoon = () => {
    clearTimeout(settle);
    const due = Math.max(SETTLE_MS, wait - (performance.now() - fetchedAt));
    const urgent = performance.now() - fetchedAt > Math.max(FETCH_EVERY_MS, wait);
    settle = setTimeout(() => (fetching ??= refresh().finally(() => (fetching = null))), urgent ? 0 : due);
  };
  const pushed = (update) => {
    if (update.resync || !update.pose || !estimate || update.steps !== estimate.steps + 1) {
      if (!estimate || update.steps !== estimate.steps) refreshSoon(); // missed a step: fetch it all
      return;
    }
    const start = performance.now();
    estimate.steps = update.steps;
    estimate.poses.push(update.pose);
    Object.assign(estimate.landmarks, update.landmarks);
    if (estimate.loop_closures) estimate.loop_closures.push(...update.loop_closures);
    if (estimate.outliers && update.rejected) { // the step's own; older decisions come with the next fetch
      estimate.outliers.loop_closures.push(...update.rejected.loop_closures);
      estimate.outliers.measurements.push(...update.rejected.measurements);
    }
    map.draw(estimate);
    showKinds();
    showStats(estimate, 0, performance.now() - start, map);
    refreshSoon();
  };

  await refresh();
  if (await pushing(pushed)) return;
  for (;;) { // no push: poll the step count
    do await sleep(wait);
    while (document.hidden); // nobody looks: ask nothing
    try {
      const { counts } = await getJSON(base);
      if (counts.steps !== estimate.steps) await refresh();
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
  }
}

// Follow the session's pushes until the service closes for good (true), or false if no push can be had.
function pushing(pushed) {
  return new Promise((resolve) => {
    let opened = false;
    const socket = new WebSocket(`${SOCKET_ROOT}${base}/follow`, socketProtocols());
    socket.onopen = () => (opened = true);
    socket.onmessage = (event) => pushed(JSON.parse(event.data));
    socket.onclose = (event) => {
      if (event.code === 4404) {
        status.textContent = "no such session (deleted?)";
        status.className = "error";
        resolve(true);
      } else resolve(false); // never opened, or lost: poll instead (and so notice the service come back)
      if (opened && event.code !== 4404) {
        status.textContent = "following by polling";
      }
    };
  });
}

follow().catch((error) => {
  status.textContent = error.status === 404 ? "no such session" : `failed: ${error.message}`;
  status.className = "error";
});
