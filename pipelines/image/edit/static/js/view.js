// One deformed-image view (learned or marching-cubes weights): the image canvas, an overlay
// canvas with the handles, and at most one pose request in flight: while it runs, only the
// latest pose asked for waits, so a drag shows the newest pose the server can keep up with.
// The image canvas carries data-pending (requests running or waiting) and data-shown (the
// pose drawn, as JSON), which tests and scripts can wait on.

import { deform } from "./api.js";

const HANDLE_RADIUS = 5;

export class PoseView {
  constructor(parent, source, label, width, height, scale, imageId, onError) {
    this.source = source;
    this.imageId = imageId;
    this.onError = onError;
    this.width = width;
    this.height = height;
    this.root = document.createElement("div");
    this.root.className = "view";
    this.root.dataset.source = source;
    const title = document.createElement("h2");
    title.textContent = label;
    const stage = document.createElement("div");
    stage.className = "stage";
    this.canvas = document.createElement("canvas");
    this.canvas.className = "image";
    this.overlay = document.createElement("canvas");
    this.overlay.className = "overlay";
    for (const canvas of [this.canvas, this.overlay]) {
      canvas.style.width = `${width * scale}px`;
      canvas.style.height = `${height * scale}px`;
    }
    this.canvas.width = width;
    this.canvas.height = height;
    this.overlay.width = width * scale;
    this.overlay.height = height * scale;
    this.scale = scale;
    stage.append(this.canvas, this.overlay);
    this.root.append(title, stage);
    parent.append(this.root);
    this.running = null;
    this.waiting = null;
    this.frame = null;
    this.rest = null;
    this.showRest = false;
    this.mark();
  }

  mark() {
    this.canvas.dataset.pending = String((this.running ? 1 : 0) + (this.waiting ? 1 : 0));
  }

  // Image pixel (u, v) (pixel centres are integers) under a pointer event.
  pixel(event) {
    const box = this.overlay.getBoundingClientRect();
    return [(event.clientX - box.left) / box.width * this.width - 0.5,
            (event.clientY - box.top) / box.height * this.height - 0.5];
  }

  request(pose) {
    this.waiting = pose;
    this.mark();
    if (!this.running) this.next();
  }

  async next() {
    this.running = this.waiting;
    this.waiting = null;
    this.mark();
    if (!this.running) return;
    const pose = this.running;
    try {
      const blob = await deform(this.imageId, pose);
      this.frame = await createImageBitmap(blob, {premultiplyAlpha: "none",
                                                  colorSpaceConversion: "none"});
      this.canvas.dataset.shown = JSON.stringify(pose);
      this.draw();
    } catch (error) {
      this.onError(error, this, pose);
    }
    this.running = null;
    this.next();
  }

  draw() {
    const context = this.canvas.getContext("2d");
    const picture = this.showRest ? this.rest : this.frame || this.rest;
    context.clearRect(0, 0, this.width, this.height);
    if (picture) context.drawImage(picture, 0, 0);
  }

  drawHandles(handles) {
    const context = this.overlay.getContext("2d");
    const s = this.scale;
    const at = (u, v) => [(u + 0.5) * s, (v + 0.5) * s];
    context.clearRect(0, 0, this.overlay.width, this.overlay.height);
    handles.list.forEach((h, index) => {
      const [x0, y0] = at(h.u, h.v);
      const [x1, y1] = at(h.tu, h.tv);
      context.strokeStyle = "rgba(255, 255, 255, 0.9)";
      context.lineWidth = 1;
      context.beginPath();
      context.moveTo(x0, y0);
      context.lineTo(x1, y1);
      context.stroke();
      context.beginPath();
      context.arc(x0, y0, 2, 0, 2 * Math.PI);
      context.stroke();
      context.fillStyle = index === handles.selected ? "#ff3" : "#f33";
      context.strokeStyle = "#000";
      context.beginPath();
      context.arc(x1, y1, HANDLE_RADIUS, 0, 2 * Math.PI);
      context.fill();
      context.stroke();
      if (h.dz !== 0) {
        context.fillStyle = "#fff";
        context.font = "11px sans-serif";
        context.fillText(`dz ${h.dz > 0 ? "+" : ""}${Math.round(h.dz)}`, x1 + 7, y1 - 7);
      }
    });
  }

  remove() {
    this.root.remove();
  }
}
