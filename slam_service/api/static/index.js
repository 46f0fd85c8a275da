// GET /: every session the key may see, each linking to its map.
import { getJSON } from "./api.js";

// The settings in a line: the model, the world if any, the noises (a number, or one per coordinate).
function settings({ model = "point", world_size: world, motion_noise: motion, measurement_noise: sensing, noise_model }) {
  const noises = [motion, sensing].filter((v) => v !== undefined).map((v) => (Array.isArray(v) ? `[${v.join(", ")}]` : v));
  const noise = `noise ${noises.join(" / ")}${noise_model ? ` (${noise_model})` : ""}`;
  return [model, world === undefined || world === null ? null : `world ${world}`, noise].filter(Boolean).join(", ");
}

function row(session) {
  const tr = document.createElement("tr");
  const link = document.createElement("a");
  link.href = `sessions/${encodeURIComponent(session.id)}/view`;
  link.textContent = session.name ?? "(unnamed)";
  const cells = [
    link,
    session.id,
    new Date(session.created_at * 1000).toLocaleString(),
    settings(session),
  ];
  for (const content of cells) tr.insertCell().append(content);
  tr.dataset.session = session.id;
  return tr;
}

const status = document.getElementById("status");
try {
  const sessions = await getJSON("sessions");
  document.querySelector("#sessions tbody").replaceChildren(...sessions.map(row));
  status.textContent = `${sessions.length} session${sessions.length === 1 ? "" : "s"}`;
} catch (error) {
  status.textContent = `could not list the sessions: ${error.message}`;
}
