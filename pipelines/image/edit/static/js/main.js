// The page: open an image (file picker, drop, or the one given to `popout edit`), propose a
// mask when it has no alpha, wait for the reconstruction, then edit handles in one view per
// weight source and export what reproduces the result with `popout deform-image`.

import * as api from "./api.js";
import { Handles } from "./handles.js";
import { MaskEditor } from "./mask.js";
import { PoseView } from "./view.js";

const $ = (id) => document.getElementById(id);
const SOURCES = {learned: "learned Laplacian", marching_cubes: "marching cubes"};
const POLL_MS = 400;
// A pointer within this many screen pixels of a handle grabs it.
const GRAB_PX = 9;
// Depth change per wheel notch, in pixels.
const WHEEL_DZ = 2;

const state = {
  id: null, width: 0, height: 0, scale: 1, rest: null, object: null, mask: null,
  flags: [], views: {}, handles: new Handles(), drag: null, points: null, pointsView: null,
};
const maskEditor = new MaskEditor($("mask-canvas"), $("brush"));

function say(text, name = document.body.dataset.state) {
  document.body.dataset.state = name;
  $("status").textContent = text;
}

function progress(fraction, label) {
  $("progress").hidden = fraction === null;
  if (fraction === null) return;
  $("progress").querySelector(".bar").style.width = `${Math.round(100 * fraction)}%`;
  $("progress").querySelector(".label").textContent = label;
}

function displayScale(width, height) {
  const fit = Math.min(640 / Math.max(width, height), 4);
  return fit >= 1 ? Math.floor(fit) : fit;
}

function pixelsOf(bitmap) {
  const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
  const context = canvas.getContext("2d", {willReadFrequently: true});
  context.drawImage(bitmap, 0, 0);
  return context.getImageData(0, 0, bitmap.width, bitmap.height).data;
}

// The object's pixels (1 on the object) from the alpha channel or a mask's red channel.
function objectOf(data, channel) {
  const object = new Uint8Array(data.length / 4);
  for (let i = 0; i < object.length; i += 1) object[i] = data[4 * i + channel] > 127 ? 1 : 0;
  return object;
}

function reset() {
  state.id = null;
  state.handles.clear();
  state.points = null;
  for (const view of Object.values(state.views)) view.remove();
  state.views = {};
  $("editor").hidden = true;
  $("mask-step").hidden = true;
  $("view3d").hidden = true;
  $("show-3d").checked = false;
  $("show-marching").checked = false;
  $("show-marching").disabled = true;
}

async function open(file, mask = null) {
  reset();
  try {
    state.rest = await createImageBitmap(file, {premultiplyAlpha: "none",
                                               colorSpaceConversion: "none"});
  } catch (error) {
    say(`cannot open that file as an image (${error.message})`, "empty");
    return;
  }
  state.file = file;
  state.width = state.rest.width;
  state.height = state.rest.height;
  state.scale = displayScale(state.width, state.height);
  const data = pixelsOf(state.rest);
  const alpha = data.some((value, i) => i % 4 === 3 && value < 255);
  if (mask) {
    state.object = objectOf(pixelsOf(await createImageBitmap(mask)), 0);
  } else if (alpha) {
    state.object = objectOf(data, 3);
  } else {
    await proposeMask(file);
    return;
  }
  await reconstruct(file, mask);
}

async function proposeMask(file) {
  say("finding the object (GrabCut)…", "masking");
  try {
    await maskEditor.open(state.rest, await api.automask(file), state.scale);
  } catch (error) {
    say(error.message, "empty");
    return;
  }
  $("mask-step").hidden = false;
  say("correct the mask with the brush, then reconstruct", "masking");
}

async function reconstruct(file, mask) {
  state.mask = mask;
  $("mask-step").hidden = true;
  say("uploading…", "reconstructing");
  let answer;
  try {
    answer = await api.upload(file, mask);
  } catch (error) {
    say(error.message, "empty");
    return;
  }
  state.id = answer.id;
  const id = answer.id;
  for (;;) {
    const status = await api.status(id);
    if (state.id !== id) return;
    if (status.status === "failed") {
      progress(null);
      say(`reconstruction failed: ${status.error}`, "failed");
      return;
    }
    if (status.status === "ready") break;
    progress(status.progress, status.stage);
    say("reconstructing in 3D…", "reconstructing");
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
  }
  progress(null);
  $("editor").hidden = false;
  $("export-mask").hidden = !mask;
  rebuildViews();
  say("ready: click the object to add a handle", "ready");
  watchMarchingCubes(id);
}

async function watchMarchingCubes(id) {
  for (;;) {
    const status = await api.status(id);
    if (state.id !== id) return;
    const source = status.weights.marching_cubes || "";
    $("marching-state").textContent = source === "ready" ? "" : `(${source})`;
    if (source !== "preparing") {
      $("show-marching").disabled = source !== "ready";
      return;
    }
    await new Promise((resolve) => setTimeout(resolve, 4 * POLL_MS));
  }
}

function visibleSources() {
  const sources = [];
  if ($("show-learned").checked) sources.push("learned");
  if ($("show-marching").checked) sources.push("marching_cubes");
  return sources;
}

function rebuildViews() {
  const wanted = visibleSources();
  for (const [source, view] of Object.entries(state.views)) {
    if (!wanted.includes(source)) {
      view.remove();
      delete state.views[source];
    }
  }
  for (const source of wanted) {
    if (state.views[source]) continue;
    const view = new PoseView($("views"), source, SOURCES[source], state.width, state.height,
                              state.scale, state.id, onPoseError);
    view.rest = state.rest;
    view.showRest = $("show-rest").checked;
    listen(view);
    state.views[source] = view;
  }
  update();
}

// A handle the server finds off the object (the mask, or the reconstruction's surface) is
// removed, found by its pixel in the pose that failed (another view may have removed it).
function onPoseError(error, view, pose) {
  const off = /^handle (\d+) at pixel/.exec(error.message);
  if (off) {
    const [u, v] = pose.handles[Number(off[1]) - 1];
    const index = state.handles.list.findIndex((h) => h.u === u && h.v === v);
    if (index >= 0) {
      state.handles.remove(index);
      state.drag = null;
      update();
    }
  }
  say(`${SOURCES[view.source]}: ${error.message}`);
}

function onObject(u, v) {
  return u >= 0 && v >= 0 && u < state.width && v < state.height
    && state.object[v * state.width + u] === 1;
}

function listen(view) {
  const overlay = view.overlay;
  const grab = () => Math.max(GRAB_PX / view.scale, 1.5);
  overlay.addEventListener("contextmenu", (event) => {
    event.preventDefault();
    const index = state.handles.near(...view.pixel(event), grab());
    if (index >= 0) {
      state.handles.remove(index);
      update();
      refresh3d();
    }
  });
  overlay.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    const [u, v] = view.pixel(event);
    let index = state.handles.near(u, v, grab());
    if (index < 0) {
      const [pu, pv] = [Math.round(u), Math.round(v)];
      if (!onObject(pu, pv) || state.handles.has(pu, pv)) {
        say(`pixel (${pu}, ${pv}) is not on the object: click on it to add a handle`);
        return;
      }
      index = state.handles.add(pu, pv);
      say(`handle ${index + 1} at (${pu}, ${pv}); drag it to move`);
    }
    state.handles.selected = index;
    state.drag = {index, y: event.clientY};
    overlay.setPointerCapture(event.pointerId);
    document.body.classList.add("dragging");
    update();
    refresh3d();
  });
  overlay.addEventListener("pointermove", (event) => {
    if (!state.drag) return;
    if (event.shiftKey) {
      state.handles.push(state.drag.index, (event.clientY - state.drag.y) / view.scale);
    } else {
      state.handles.moveTo(state.drag.index, ...view.pixel(event));
    }
    state.drag.y = event.clientY;
    update();
  });
  overlay.addEventListener("pointerup", () => {
    state.drag = null;
    document.body.classList.remove("dragging");
  });
  overlay.addEventListener("wheel", (event) => {
    let index = state.handles.near(...view.pixel(event), grab());
    if (index < 0) index = state.handles.selected;
    if (index < 0) return;
    event.preventDefault();
    state.handles.push(index, Math.sign(event.deltaY) * WHEEL_DZ);
    update();
  }, {passive: false});
}

function update() {
  for (const view of Object.values(state.views)) {
    view.drawHandles(state.handles);
    if (state.handles.list.length) {
      view.request(state.handles.pose(view.source));
    } else {
      view.frame = null;
      view.draw();
    }
  }
  const pose = state.handles.pose(visibleSources()[0] || "learned");
  $("reproduce").textContent = state.handles.list.length ? "Reproduce: popout deform-image "
    + `IMAGE${state.mask ? " --mask mask.png" : ""} --handles handles.txt --targets targets.txt`
    + ` --out deformed.png${pose.weights === "learned" ? "" : " --weights-from marching_cubes"}`
    + (state.flags.length ? ` ${state.flags.join(" ")}` : "") : "";
}

async function refresh3d() {
  if ($("view3d").hidden || !state.id) return;
  const { PointsView } = await import("./view3d.js");
  if (!state.pointsView) state.pointsView = new PointsView($("view3d").querySelector("canvas"));
  try {
    if (!state.points) {
      state.points = await api.points(state.id);
      state.pointsView.load(state.points);
    }
    const handles = state.handles.pose("learned").handles;
    const source = visibleSources()[0] || "learned";
    const weights = handles.length ? await api.weights(state.id, handles, source) : null;
    state.pointsView.colour(weights, state.handles.selected);
  } catch (error) {
    say(`3D view: ${error.message}`);
  }
}

function download(blob, name) {
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = name;
  link.click();
  setTimeout(() => URL.revokeObjectURL(link.href), 10000);
}

async function exporting(what, make) {
  if (!state.handles.list.length && what !== "mask.png") {
    say("add a handle first");
    return;
  }
  try {
    download(await make(), what);
    say(`exported ${what}`);
  } catch (error) {
    say(`export ${what}: ${error.message}`);
  }
}

const currentPose = () => state.handles.pose(visibleSources()[0] || "learned");
$("export-png").addEventListener("click", () => exporting(
  "deformed.png", () => api.deform(state.id, currentPose())));
$("export-gif").addEventListener("click", () => exporting(
  "motion.gif", () => api.motion(state.id, currentPose())));
$("export-handles").addEventListener("click", () => exporting(
  "handles.txt", async () => new Blob([state.handles.handlesText()], {type: "text/plain"})));
$("export-targets").addEventListener("click", () => exporting(
  "targets.txt", async () => new Blob([state.handles.targetsText()], {type: "text/plain"})));
$("export-mask").addEventListener("click", () => exporting("mask.png", async () => state.mask));
$("clear").addEventListener("click", () => {
  state.handles.clear();
  update();
  refresh3d();
});
$("show-learned").addEventListener("change", rebuildViews);
$("show-marching").addEventListener("change", rebuildViews);
$("show-rest").addEventListener("change", () => {
  for (const view of Object.values(state.views)) {
    view.showRest = $("show-rest").checked;
    view.draw();
  }
});
$("show-3d").addEventListener("change", () => {
  $("view3d").hidden = !$("show-3d").checked;
  refresh3d();
});
$("mask-accept").addEventListener("click", async () => {
  const mask = await maskEditor.blob();
  state.object = objectOf(pixelsOf(await createImageBitmap(mask)), 0);
  reconstruct(state.file, mask);
});
$("file").addEventListener("change", (event) => {
  if (event.target.files.length) open(event.target.files[0]);
});
document.addEventListener("dragover", (event) => event.preventDefault());
document.addEventListener("drop", (event) => {
  event.preventDefault();
  if (event.dataTransfer.files.length) open(event.dataTransfer.files[0]);
});

(async () => {
  const given = await api.startup();
  state.flags = given.flags;
  if (given.image) {
    const mask = given.mask ? await api.startupFile("mask") : null;
    open(await api.startupFile("image"), mask);
  } else {
    say("open an image to start", "empty");
  }
})();
