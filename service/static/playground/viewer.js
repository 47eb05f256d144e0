// The 3D view: a GLB from the server (meshopt-compressed: three.js's own MeshoptDecoder, served
// from /static/three), orbit and zoom (OrbitControls), coloured by its normals (MeshNormalMaterial,
// using the field-gradient normals the server writes) or, when the file has COLOR_0, by its vertex
// colours under two lights; wireframe on demand; dimmed and labelled while what it shows is stale.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { MeshoptDecoder } from "three/addons/libs/meshopt_decoder.module.js";

export const BACKGROUND = 0x1b1f27;
// Whether the meshopt decoder's WebAssembly compiled (a page whose CSP forbids it asks for plain GLB).
export const meshoptReady = MeshoptDecoder.ready.then(() => true, () => false);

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
    this.colored = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.6, metalness: 0.0 });
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x445566, 1.6));
    this.light = new THREE.DirectionalLight(0xffffff, 1.8);
    this.scene.add(this.light, this.light.target);
    this.loader = new GLTFLoader().setMeshoptDecoder(MeshoptDecoder);
    this.shading = "colors"; // "colors": COLOR_0 where the file has it; "normals": always normals
    this.hasColors = false;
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

  draw() {
    this.light.position.copy(this.camera.position); // a headlight, a little above the eye
    this.light.target.position.copy(this.controls.target);
    this.renderer.render(this.scene, this.camera);
  }

  set wireframe(on) {
    this.material.wireframe = on;
    this.colored.wireframe = on;
    this.draw();
  }

  // "colors" or "normals": how a mesh with vertex colours is drawn.
  setShading(mode) {
    this.shading = mode;
    this.paint();
    this.draw();
  }

  paint() {
    const useColors = this.shading === "colors";
    this.model?.traverse((node) => {
      if (node.isMesh) node.material = useColors && node.geometry.attributes.color ? this.colored : this.material;
    });
  }

  // Marks the picture as not the current request's (an error, or work under way).
  set stale(on) {
    this.canvas.parentElement.classList.toggle("stale", on);
  }

  // Replaces the shown model by the GLB in `bytes`; frames it when `frame` (a new example).
  async show(bytes, { frame = false } = {}) {
    const gltf = await this.loader.parseAsync(bytes, "");
    const model = gltf.scene;
    this.hasColors = false;
    model.traverse((node) => {
      if (node.isMesh && node.geometry.attributes.color) this.hasColors = true;
    });
    if (this.model) {
      this.scene.remove(this.model);
      this.model.traverse((node) => node.isMesh && node.geometry.dispose());
    }
    this.model = model;
    this.paint();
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
    this.model.updateMatrixWorld(true); // quantized files scale their positions by a node transform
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
