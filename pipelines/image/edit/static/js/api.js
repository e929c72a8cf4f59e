// The HTTP API of `popout edit` (README, "Interactive editing"): one function per route.
// Every failure is thrown as an Error whose message is the server's one-line {"error"}.

async function check(response) {
  if (response.ok) return response;
  let message = `${response.status} ${response.statusText}`;
  try {
    message = (await response.json()).error || message;
  } catch (ignored) { /* not JSON: keep the status line */ }
  throw new Error(message);
}

function postJson(url, body) {
  return fetch(url, {method: "POST", headers: {"Content-Type": "application/json"},
                     body: JSON.stringify(body)}).then(check);
}

export async function startup() {
  return (await check(await fetch("/api/startup"))).json();
}

export async function startupFile(name) {
  return (await check(await fetch(`/api/startup/${name}`))).blob();
}

export async function automask(image) {
  const form = new FormData();
  form.append("image", image, "image");
  return (await check(await fetch("/api/masks", {method: "POST", body: form}))).blob();
}

export async function upload(image, mask) {
  const form = new FormData();
  form.append("image", image, "image");
  if (mask) form.append("mask", mask, "mask.png");
  return (await check(await fetch("/api/images", {method: "POST", body: form}))).json();
}

export async function status(id) {
  return (await check(await fetch(`/api/images/${id}`))).json();
}

export async function deform(id, pose) {
  return (await postJson(`/api/images/${id}/deform`, pose)).blob();
}

export async function motion(id, pose, frames = 12) {
  return (await postJson(`/api/images/${id}/motion`, {...pose, frames})).blob();
}

export async function weights(id, handles, source) {
  return (await postJson(`/api/images/${id}/weights`, {handles, weights: source})).json();
}

export async function points(id) {
  return (await check(await fetch(`/api/images/${id}/points`))).json();
}
