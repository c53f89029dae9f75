// The first-person 3D view (SPEC §3): grass, grey walls, the red translucent CZ, cows
// (spherical black-and-white body, cubic head with horns) facing their motion, the
// co-herder as a blue capsule (blue, not the thesis' red: the zone is red). Plane (x, y) maps to three.js (x, -z); yaw a (from +y,
// clockwise) is a rotation of -a about three's up axis.

import * as THREE from "three";
import type { FieldInfo } from "./protocol";

export const EYE_HEIGHT = 1.7;
export const FOV_H_DEG = 97.6;
export const FOV_V_DEG = 60;
/** Width / height of the view that gives 97.6 x 60 degrees. */
export const VIEW_ASPECT = Math.tan((FOV_H_DEG * Math.PI) / 360) / Math.tan((FOV_V_DEG * Math.PI) / 360);

function canvasTexture(size: number, draw: (ctx: CanvasRenderingContext2D) => void): THREE.CanvasTexture {
  const c = document.createElement("canvas");
  c.width = c.height = size;
  draw(c.getContext("2d")!);
  const t = new THREE.CanvasTexture(c);
  t.colorSpace = THREE.SRGBColorSpace;
  return t;
}

function grassTexture(): THREE.CanvasTexture {
  const t = canvasTexture(256, (ctx) => {
    ctx.fillStyle = "#5f8f3a";
    ctx.fillRect(0, 0, 256, 256);
    let seed = 7;
    const rnd = () => ((seed = (seed * 16807) % 2147483647) / 2147483647);
    for (let i = 0; i < 5000; i++) {
      const g = 110 + Math.floor(rnd() * 70);
      ctx.fillStyle = `rgb(${60 + Math.floor(rnd() * 30)},${g},${40 + Math.floor(rnd() * 20)})`;
      ctx.fillRect(rnd() * 256, rnd() * 256, 1 + rnd() * 2, 2 + rnd() * 4);
    }
  });
  t.wrapS = t.wrapT = THREE.RepeatWrapping;
  t.repeat.set(40, 30);
  return t;
}

function cowHideTexture(seed: number): THREE.CanvasTexture {
  return canvasTexture(128, (ctx) => {
    ctx.fillStyle = "#f4f4f0";
    ctx.fillRect(0, 0, 128, 128);
    ctx.fillStyle = "#141414";
    let s = seed * 7919 + 1;
    const rnd = () => ((s = (s * 16807) % 2147483647) / 2147483647);
    for (let i = 0; i < 7; i++) {
      ctx.beginPath();
      ctx.ellipse(rnd() * 128, rnd() * 128, 8 + rnd() * 18, 6 + rnd() * 14, rnd() * Math.PI, 0, Math.PI * 2);
      ctx.fill();
    }
  });
}

/** A cow: spherical body, cubic head with two horns, facing +z' (its local forward). */
function makeCow(i: number): THREE.Group {
  const g = new THREE.Group();
  const body = new THREE.Mesh(new THREE.SphereGeometry(0.55, 24, 16), new THREE.MeshLambertMaterial({ map: cowHideTexture(i + 1) }));
  body.position.y = 0.75;
  g.add(body);
  const headMat = new THREE.MeshLambertMaterial({ color: 0xf0f0ea });
  const head = new THREE.Mesh(new THREE.BoxGeometry(0.38, 0.36, 0.42), headMat);
  head.position.set(0, 0.95, -0.68);
  g.add(head);
  const nose = new THREE.Mesh(new THREE.BoxGeometry(0.3, 0.16, 0.08), new THREE.MeshLambertMaterial({ color: 0xe8a8a0 }));
  nose.position.set(0, 0.88, -0.92);
  g.add(nose);
  const hornMat = new THREE.MeshLambertMaterial({ color: 0xe8dcc0 });
  for (const side of [-1, 1]) {
    const horn = new THREE.Mesh(new THREE.ConeGeometry(0.05, 0.22, 8), hornMat);
    horn.position.set(side * 0.16, 1.2, -0.7);
    horn.rotation.z = -side * 0.5;
    g.add(horn);
  }
  const legMat = new THREE.MeshLambertMaterial({ color: 0x202020 });
  for (const [lx, lz] of [[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]]) {
    const leg = new THREE.Mesh(new THREE.CylinderGeometry(0.06, 0.06, 0.45, 6), legMat);
    leg.position.set(lx, 0.22, lz);
    g.add(leg);
  }
  return g;
}

/** The co-herder's colour: blue, so that it never reads as part of the red zone (the
 * thesis' build drew it red, like the zone). */
export const CO_HERDER_COLOUR = 0x2a6fdb;

function makeCoHerder(): THREE.Group {
  const g = new THREE.Group();
  const capsule = new THREE.Mesh(new THREE.CapsuleGeometry(0.4, 1.0, 8, 16), new THREE.MeshLambertMaterial({ color: CO_HERDER_COLOUR }));
  capsule.position.y = 0.9;
  g.add(capsule);
  return g;
}

export class FieldView {
  readonly renderer: THREE.WebGLRenderer;
  readonly scene = new THREE.Scene();
  readonly camera: THREE.PerspectiveCamera;
  private cows: THREE.Group[] = [];
  private herders: THREE.Group[] = [];

  constructor(canvas: HTMLCanvasElement, private field: FieldInfo) {
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.camera = new THREE.PerspectiveCamera(FOV_V_DEG, VIEW_ASPECT, 0.1, 400);
    this.camera.rotation.order = "YXZ";
    this.scene.background = new THREE.Color(0x9cc8ec);
    this.scene.fog = new THREE.Fog(0x9cc8ec, 90, 220);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x557733, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.4);
    sun.position.set(30, 60, 20);
    this.scene.add(sun);
    this.build();
  }

  private build(): void {
    const { half_width: hw, half_depth: hd, cz_radius: r } = this.field;
    const ground = new THREE.Mesh(new THREE.PlaneGeometry(2 * hw + 40, 2 * hd + 40), new THREE.MeshLambertMaterial({ map: grassTexture() }));
    ground.rotation.x = -Math.PI / 2;
    this.scene.add(ground);
    const wallMat = new THREE.MeshLambertMaterial({ color: 0x8a8a8a });
    const h = 2.0, t = 0.4;
    for (const [w, d, x, z] of [
      [2 * hw + 2 * t, t, 0, -hd - t / 2], [2 * hw + 2 * t, t, 0, hd + t / 2],
      [t, 2 * hd, -hw - t / 2, 0], [t, 2 * hd, hw + t / 2, 0],
    ]) {
      const wall = new THREE.Mesh(new THREE.BoxGeometry(w, h, d), wallMat);
      wall.position.set(x, h / 2, z);
      this.scene.add(wall);
    }
    const czMat = new THREE.MeshBasicMaterial({ color: 0xff2020, transparent: true, opacity: 0.35, side: THREE.DoubleSide, depthWrite: false });
    const cz = new THREE.Mesh(new THREE.CylinderGeometry(r, r, 1.2, 48, 1, true), czMat);
    cz.position.y = 0.6;
    this.scene.add(cz);
    const disc = new THREE.Mesh(new THREE.CircleGeometry(r, 48), new THREE.MeshBasicMaterial({ color: 0xff3030, transparent: true, opacity: 0.45, depthWrite: false }));
    disc.rotation.x = -Math.PI / 2;
    disc.position.y = 0.02;
    this.scene.add(disc);
  }

  /** Sets how many cows and herders there are (a new trial). */
  setCounts(nTargets: number, nHerders: number): void {
    for (const c of this.cows) this.scene.remove(c);
    for (const h of this.herders) this.scene.remove(h);
    this.cows = Array.from({ length: nTargets }, (_, i) => makeCow(i));
    this.herders = Array.from({ length: nHerders }, () => makeCoHerder());
    for (const c of this.cows) this.scene.add(c);
    for (const h of this.herders) this.scene.add(h);
  }

  /** A cow at plane (x, y) facing its motion (heading kept when it stands still). */
  placeCow(i: number, x: number, y: number, vx: number, vy: number): void {
    const c = this.cows[i];
    if (!c) return;
    c.position.set(x, 0, -y);
    if (Math.hypot(vx, vy) > 0.05) c.rotation.y = -Math.atan2(vx, vy);
  }

  /** Another herder; `visible` false for our own. */
  placeHerder(i: number, x: number, y: number, visible: boolean): void {
    const h = this.herders[i];
    if (!h) return;
    h.visible = visible;
    h.position.set(x, 0, -y);
  }

  /** The eye at plane (x, y), looking along yaw with pitch (radians, up positive). */
  setEye(x: number, y: number, yaw: number, pitch: number): void {
    this.camera.position.set(x, EYE_HEIGHT, -y);
    this.camera.rotation.set(pitch, -yaw, 0);
  }

  /** Fits the 97.6 x 60 degree view into the window, letterboxed. */
  resize(width: number, height: number): { w: number; h: number } {
    let w = width, h = Math.round(width / VIEW_ASPECT);
    if (h > height) {
      h = height;
      w = Math.round(height * VIEW_ASPECT);
    }
    this.renderer.setSize(w, h, true);
    return { w, h };
  }

  render(): void {
    this.renderer.render(this.scene, this.camera);
  }
}
