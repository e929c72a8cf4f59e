// The 3D view: the reconstructed points (three.js), coloured by the selected handle's weight
// from blue (0) through purple to red (1), the handles' points drawn larger and yellow; orbit
// with the mouse. Colours are given in sRGB (three.js works in linear light).

import * as THREE from "three";
import { OrbitControls } from "/static/vendor/three/OrbitControls.js";

export class PointsView {
  constructor(canvas) {
    this.renderer = new THREE.WebGLRenderer({canvas, antialias: true});
    this.renderer.setPixelRatio(window.devicePixelRatio);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(35, 1, 0.01, 100);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.addEventListener("change", () => this.render());
    this.points = null;
    this.marks = null;
  }

  // Points arrive in the image camera's frame (x right, y down, z away from the viewer).
  load(data) {
    const positions = new Float32Array(data.points.length * 3);
    data.points.forEach(([x, y, z], i) => positions.set([x, -y, -z], 3 * i));
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(positions, 3));
    geometry.computeBoundingSphere();
    const {center, radius} = geometry.boundingSphere;
    geometry.translate(-center.x, -center.y, -center.z);
    this.rest = data.colors;
    this.colours = new THREE.BufferAttribute(new Float32Array(positions.length), 3);
    geometry.setAttribute("color", this.colours);
    this.points = new THREE.Points(geometry, new THREE.PointsMaterial(
      {size: radius / 60, vertexColors: true}));
    this.scene.add(this.points);
    this.camera.position.set(0, 0, 3.2 * radius);
    this.controls.update();
    this.colour(null, -1);
  }

  // Colour by column `selected` of weights {indices, weights} (the input colours when null).
  colour(weights, selected) {
    if (!this.points) return;
    const array = this.colours.array;
    const colour = new THREE.Color();
    this.rest.forEach((rgb, i) => {
      if (weights && selected >= 0) {
        const w = weights.weights[i][selected];
        colour.setRGB(0.1 + 0.8 * w, 0.15, 0.85 - 0.75 * w, THREE.SRGBColorSpace);
      } else {
        colour.setRGB(rgb[0], rgb[1], rgb[2], THREE.SRGBColorSpace);
      }
      array.set([colour.r, colour.g, colour.b], 3 * i);
    });
    this.colours.needsUpdate = true;
    if (this.marks) this.scene.remove(this.marks);
    this.marks = null;
    if (weights) {
      const position = this.points.geometry.getAttribute("position");
      const marked = new Float32Array(weights.indices.length * 3);
      weights.indices.forEach((index, k) => marked.set(
        [position.getX(index), position.getY(index), position.getZ(index)], 3 * k));
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute("position", new THREE.BufferAttribute(marked, 3));
      this.marks = new THREE.Points(geometry, new THREE.PointsMaterial(
        {size: this.points.material.size * 5, color: 0xffff33}));
      this.scene.add(this.marks);
    }
    this.render();
  }

  render() {
    const canvas = this.renderer.domElement;
    this.renderer.setSize(canvas.clientWidth, canvas.clientHeight, false);
    this.camera.aspect = canvas.clientWidth / canvas.clientHeight;
    this.camera.updateProjectionMatrix();
    this.renderer.render(this.scene, this.camera);
  }
}
