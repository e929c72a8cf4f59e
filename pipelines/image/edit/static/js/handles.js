// The handles of one image: each a rest pixel (u, v) on the object and a target (tu, tv, dz),
// dz in pixels at the handle's depth, positive away from the camera. The text files are
// `popout deform-image`'s --handles and --targets formats, with the very numbers the
// server was sent, so that deform-image reproduces the page's image.

// Targets are kept to hundredths of a pixel: the shortest decimal of such a number reads back
// as the same double in Python.
const round2 = (x) => Math.round(x * 100) / 100;

export class Handles {
  constructor() {
    this.list = [];
    this.selected = -1;
  }

  add(u, v) {
    this.list.push({u, v, tu: u, tv: v, dz: 0});
    this.selected = this.list.length - 1;
    return this.selected;
  }

  remove(index) {
    this.list.splice(index, 1);
    if (this.selected >= this.list.length) this.selected = this.list.length - 1;
  }

  clear() {
    this.list = [];
    this.selected = -1;
  }

  moveTo(index, tu, tv) {
    this.list[index].tu = round2(tu);
    this.list[index].tv = round2(tv);
  }

  push(index, dz) {
    this.list[index].dz = round2(this.list[index].dz + dz);
  }

  // The handle whose target (or rest pixel) lies within `radius` pixels of (u, v), nearest first.
  near(u, v, radius) {
    let best = -1;
    let bestDistance = radius;
    this.list.forEach((h, index) => {
      const distance = Math.min(Math.hypot(h.tu - u, h.tv - v), Math.hypot(h.u - u, h.v - v));
      if (distance <= bestDistance) {
        best = index;
        bestDistance = distance;
      }
    });
    return best;
  }

  has(u, v) {
    return this.list.some((h) => h.u === u && h.v === v);
  }

  pose(source) {
    return {handles: this.list.map((h) => [h.u, h.v]),
            targets: this.list.map((h) => [h.tu, h.tv, h.dz]), weights: source};
  }

  handlesText() {
    return this.list.map((h) => `${h.u} ${h.v}\n`).join("");
  }

  targetsText() {
    return this.list.map((h) => `${h.tu} ${h.tv} ${h.dz}\n`).join("");
  }
}
