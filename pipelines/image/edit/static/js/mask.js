// The mask step for an image without alpha: the automatic mask over the image in red, and a
// round brush that paints it (left button adds, right button or Alt erases). The mask is kept
// at the image's size, white on black, and sent to the server as a PNG.

export class MaskEditor {
  constructor(canvas, brush) {
    this.canvas = canvas;
    this.brush = brush;
    this.painting = null;
    canvas.addEventListener("contextmenu", (event) => event.preventDefault());
    canvas.addEventListener("pointerdown", (event) => {
      this.painting = event.button === 2 || event.altKey ? "erase" : "add";
      canvas.setPointerCapture(event.pointerId);
      this.paint(event);
    });
    canvas.addEventListener("pointermove", (event) => this.painting && this.paint(event));
    canvas.addEventListener("pointerup", () => { this.painting = null; });
  }

  async open(bitmap, maskBlob, scale) {
    this.image = bitmap;
    const {width, height} = bitmap;
    this.mask = new OffscreenCanvas(width, height);
    const context = this.mask.getContext("2d");
    context.fillStyle = "#000";
    context.fillRect(0, 0, width, height);
    context.drawImage(await createImageBitmap(maskBlob), 0, 0);
    this.canvas.width = width;
    this.canvas.height = height;
    this.canvas.style.width = `${width * scale}px`;
    this.canvas.style.height = `${height * scale}px`;
    this.draw();
  }

  paint(event) {
    const box = this.canvas.getBoundingClientRect();
    const x = (event.clientX - box.left) / box.width * this.mask.width;
    const y = (event.clientY - box.top) / box.height * this.mask.height;
    const radius = Number(this.brush.value) * this.mask.width / box.width;
    const context = this.mask.getContext("2d");
    context.fillStyle = this.painting === "add" ? "#fff" : "#000";
    context.beginPath();
    context.arc(x, y, radius, 0, 2 * Math.PI);
    context.fill();
    this.draw();
  }

  draw() {
    const {width, height} = this.mask;
    const context = this.canvas.getContext("2d");
    context.drawImage(this.image, 0, 0);
    const tint = new OffscreenCanvas(width, height);
    const tintContext = tint.getContext("2d");
    tintContext.drawImage(this.mask, 0, 0);
    tintContext.globalCompositeOperation = "multiply";
    tintContext.fillStyle = "#f00";
    tintContext.fillRect(0, 0, width, height);
    context.globalAlpha = 0.45;
    context.globalCompositeOperation = "screen";
    context.drawImage(tint, 0, 0);
    context.globalAlpha = 1;
    context.globalCompositeOperation = "source-over";
  }

  // The mask as a PNG blob: pure white on black (the brush's anti-aliased edge thresholded).
  async blob() {
    const {width, height} = this.mask;
    const context = this.mask.getContext("2d");
    const pixels = context.getImageData(0, 0, width, height);
    for (let i = 0; i < pixels.data.length; i += 4) {
      const value = pixels.data[i] > 127 ? 255 : 0;
      pixels.data[i] = pixels.data[i + 1] = pixels.data[i + 2] = value;
      pixels.data[i + 3] = 255;
    }
    context.putImageData(pixels, 0, 0);
    return this.mask.convertToBlob({type: "image/png"});
  }
}
