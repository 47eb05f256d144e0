// The 3D view: a GLB from the server, orbit and zoom (OrbitControls), coloured by its normals
// (MeshNormalMaterial, using the field-gradient normals the server writes), wireframe on demand.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

export const BACKGROUND = 0x1b1f27;

export class Viewer {
  constructor(canvas) {
    this.canvas = canvas;
    // preserveDrawingBuffer: the picture stays readable (screenshots, tests) after it is drawn
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(BACKGROUND);
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
    this.camera.position.set(3, 2, 3);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.addEventListener("change", () => this.draw());
    this.material = new THREE.MeshNormalMaterial({ side: THREE.FrontSide });
    this.loader = new GLTFLoader();
    this.model = null;
    new ResizeObserver(() => this.resize()).observe(canvas.parentElement);
    this.resize();
  }

  resize() {
    const { clientWidth: w, clientHeight: h } = this.canvas.parentElement;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.draw();
  }

  draw() { this.renderer.render(this.scene, this.camera); }

  set wireframe(on) {
    this.material.wireframe = on;
    this.draw();
  }

  // Replaces the shown model by the GLB in `bytes`; frames it when `frame` (a new example).
  async show(bytes, { frame = false } = {}) {
    const gltf = await this.loader.parseAsync(bytes, "");
    const model = gltf.scene;
    model.traverse((node) => {
      if (node.isMesh) node.material = this.material;
    });
    if (this.model) {
      this.scene.remove(this.model);
      this.model.traverse((node) => node.isMesh && node.geometry.dispose());
    }
    this.model = model;
    this.scene.add(model);
    if (frame || !this.framed) this.frame();
    this.draw();
  }

  clear() {
    if (this.model) this.scene.remove(this.model);
    this.model = null;
    this.draw();
  }

  // Points the camera at the model's bounding sphere, from the front right and a little above.
  frame() {
    if (!this.model) return;
    const sphere = new THREE.Box3().setFromObject(this.model).getBoundingSphere(new THREE.Sphere());
    const radius = sphere.radius || 1;
    const distance = radius / Math.sin(THREE.MathUtils.degToRad(this.camera.fov / 2)) * 1.1;
    const dir = new THREE.Vector3(0.55, 0.45, 0.7).normalize(); // glTF is Y-up: scene +z is up here
    this.controls.target.copy(sphere.center);
    this.camera.position.copy(sphere.center).addScaledVector(dir, distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.framed = true;
    this.draw();
  }
}
