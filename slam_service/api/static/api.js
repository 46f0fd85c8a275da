// Data requests for the pages. The access key is asked for when the service
// answers 401, kept in sessionStorage (gone when the tab closes) and sent as
// an Authorization header, never in a URL.

const KEY = "slam-service-key";

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
  }
}

// The service's root, so that the pages also work behind a path prefix.
export const ROOT = location.pathname.replace(/(sessions\/[^/]+\/view)?$/, "");

let asking = null; // one prompt at a time, however many requests wait for it

function keyForm() {
  const form = document.createElement("form");
  form.id = "key-form";
  form.innerHTML = `<label><span class="why"></span>
    <input type="password" name="key" autocomplete="current-password" placeholder="access key" required></label>
    <button>Use key</button>`;
  document.body.prepend(form);
  return form;
}

function askForKey(refused) {
  asking ??= new Promise((resolve) => {
    const form = document.getElementById("key-form") ?? keyForm();
    form.querySelector(".why").textContent = refused
      ? "That key was refused; try another."
      : "This service needs an access key.";
    form.hidden = false;
    form.key.focus();
    form.onsubmit = (event) => {
      event.preventDefault();
      sessionStorage.setItem(KEY, form.key.value.trim());
      form.hidden = true;
      asking = null;
      resolve();
    };
  });
  return asking;
}

// The key as a WebSocket can carry it: a subprotocol beside the service's own (a browser sets no headers there).
export function socketProtocols() {
  const key = sessionStorage.getItem(KEY);
  return ["slam.v1", ...(key ? [`bearer.${key}`] : [])];
}

export const SOCKET_ROOT = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${ROOT}`;

export async function getJSON(path) {
  for (;;) {
    const key = sessionStorage.getItem(KEY);
    const headers = key ? { Authorization: `Bearer ${key}` } : {};
    const answer = await fetch(ROOT + path, { headers, cache: "no-store" });
    if (answer.status === 401) {
      await askForKey(Boolean(key));
      continue;
    }
    if (!answer.ok) {
      const body = await answer.json().catch(() => ({}));
      throw new ApiError(answer.status, body.detail ?? answer.statusText);
    }
    return answer.json();
  }
}
