// The first-person 3D view (SPEC §3): grass, grey walls, the red translucent CZ, cows
// (spherical black-and-white body, cubic head with horns) facing their motion, the
// co-herder as a blue figure (blue, not the thesis' red: the zone is red) with a nose and
// a ground arrow along its heading and a label above it, greyed while its participant is
// away; a far cow is drawn larger so it stays readable (cowScale, a block option). Plane (x, y) maps to three.js (x, -z); yaw a (from +y, clockwise) is a rotation of
// -a about three's up axis. The view fills the window: at least the thesis' 97.6 x 60
// degrees, more along the window's longer side.

import * as THREE from "three";
import type { FieldInfo } from "./protocol";
import type { Seen } from "./markers";

export const EYE_HEIGHT = 1.7;
export const FOV_H_DEG = 97.6;
export const FOV_V_DEG = 60;
/** Width / height of the view that gives 97.6 x 60 degrees. */
export const VIEW_ASPECT = Math.tan((FOV_H_DEG * Math.PI) / 360) / Math.tan((FOV_V_DEG * Math.PI) / 360);

/** The vertical field of view, degrees, for a view `aspect` wide: 60 when the window is at
 * least as wide as the thesis' view, else what keeps 97.6 degrees across. */
export function verticalFov(aspect: number): number {
  if (aspect >= VIEW_ASPECT) return FOV_V_DEG;
  return (2 * Math.atan(Math.tan((FOV_H_DEG * Math.PI) / 360) / aspect) * 180) / Math.PI;
}

/** A cow's height, m (body top; horns a centimetre above). */
export const COW_HEIGHT = 1.3;
/** A readable cow is at least this share of the view's height (24 px of 720). */
export const COW_MIN_VIEW_SHARE = 1 / 30;
/** A far cow is drawn at most this much larger. */
export const COW_MAX_SCALE = 3;

/** How much larger to draw a cow `distance` m from the eye in a view `fovVDeg` degrees
 * high so that it stays at least `COW_MIN_VIEW_SHARE` of the view's height (true size
 * nearer than about 34 m at 60 degrees; 1.8x at 60 m; at most `COW_MAX_SCALE`). */
export function cowScale(distance: number, fovVDeg: number): number {
  const viewHeightM = 2 * Math.max(0, distance) * Math.tan((fovVDeg * Math.PI) / 360);
  return Math.min(COW_MAX_SCALE, Math.max(1, (COW_MIN_VIEW_SHARE * viewHeightM) / COW_HEIGHT));
}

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

/** Grey, for a co-herder whose participant is away. */
export const AWAY_COLOUR = 0x8a8a8a;

/** A text label that keeps its size on screen (readable at any distance). */
function makeLabel(): THREE.Sprite {
  const canvas = document.createElement("canvas");
  canvas.width = 256;
  canvas.height = 64;
  const tex = new THREE.CanvasTexture(canvas);
  tex.colorSpace = THREE.SRGBColorSpace;
  const sprite = new THREE.Sprite(new THREE.SpriteMaterial({ map: tex, sizeAttenuation: false, depthTest: false, transparent: true }));
  sprite.scale.set(0.16, 0.04, 1);
  sprite.position.y = 2.35;
  sprite.renderOrder = 10;
  sprite.userData.canvas = canvas;
  return sprite;
}

function drawLabel(sprite: THREE.Sprite, text: string, away: boolean): void {
  const canvas = sprite.userData.canvas as HTMLCanvasElement;
  const ctx = canvas.getContext("2d");
  if (!ctx) return;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.font = "600 34px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  const w = Math.min(canvas.width - 4, ctx.measureText(text).width + 28);
  ctx.fillStyle = away ? "rgba(60,60,60,0.75)" : "rgba(20,50,110,0.75)";
  ctx.beginPath();
  ctx.roundRect((canvas.width - w) / 2, 6, w, canvas.height - 12, 14);
  ctx.fill();
  ctx.fillStyle = "#fff";
  ctx.fillText(text, canvas.width / 2, canvas.height / 2 + 1, canvas.width - 20);
  (sprite.material as THREE.SpriteMaterial).map!.needsUpdate = true;
}

/** The co-herder: body, head, a nose along its heading (local -z, as a cow's head) and an
 * arrow on the ground in front of it, and its label. */
function makeCoHerder(): THREE.Group {
  const g = new THREE.Group();
  const body = new THREE.MeshLambertMaterial({ color: CO_HERDER_COLOUR, transparent: true });
  const torso = new THREE.Mesh(new THREE.CapsuleGeometry(0.36, 0.8, 8, 16), body);
  torso.position.y = 0.8;
  g.add(torso);
  const head = new THREE.Mesh(new THREE.SphereGeometry(0.24, 16, 12), body);
  head.position.y = 1.62;
  g.add(head);
  const noseMat = new THREE.MeshLambertMaterial({ color: 0xffb020, transparent: true });
  const nose = new THREE.Mesh(new THREE.ConeGeometry(0.09, 0.3, 12), noseMat);
  nose.rotation.x = -Math.PI / 2; // the cone's tip along -z
  nose.position.set(0, 1.6, -0.32);
  g.add(nose);
  const arrowShape = new THREE.Shape([new THREE.Vector2(0, 1.5), new THREE.Vector2(0.45, 0.7), new THREE.Vector2(-0.45, 0.7)]);
  const arrowMat = new THREE.MeshBasicMaterial({ color: 0xffffff, transparent: true, opacity: 0.7, depthWrite: false });
  const arrow = new THREE.Mesh(new THREE.ShapeGeometry(arrowShape), arrowMat);
  arrow.rotation.x = -Math.PI / 2; // shape +y -> three -z (forward)
  arrow.position.y = 0.03;
  g.add(arrow);
  const label = makeLabel();
  g.add(label);
  g.userData = { body, noseMat, arrowMat, label, text: "", away: false };
  return g;
}

export class FieldView {
  readonly renderer: THREE.WebGLRenderer;
  readonly scene = new THREE.Scene();
  readonly camera: THREE.PerspectiveCamera;
  private cows: THREE.Group[] = [];
  private herders: THREE.Group[] = [];
  /** Far cows drawn larger to stay readable (`cowScale`; the block's `readable_cows`);
   * false: every cow at its true size, as the thesis. */
  readableCows = true;

  /** `keep`: keep the drawn frame readable (`toDataURL`), for a picture drawn once. */
  constructor(canvas: HTMLCanvasElement, private field: FieldInfo, keep = false) {
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: keep });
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

  /** Where each cow was placed last (plane x, y). */
  cowPositions(): { x: number; y: number }[] {
    return this.cows.map((c) => ({ x: c.position.x, y: -c.position.z }));
  }

  /** A cow at plane (x, y) facing its motion (heading kept when it stands still). */
  placeCow(i: number, x: number, y: number, vx: number, vy: number): void {
    const c = this.cows[i];
    if (!c) return;
    c.position.set(x, 0, -y);
    if (Math.hypot(vx, vy) > 0.05) c.rotation.y = -Math.atan2(vx, vy);
  }

  /** Another herder facing `heading` (yaw); `visible` false for our own. */
  placeHerder(i: number, x: number, y: number, heading: number, visible: boolean): void {
    const h = this.herders[i];
    if (!h) return;
    h.visible = visible;
    h.position.set(x, 0, -y);
    h.rotation.y = -heading;
  }

  /** A herder's label and whether its participant is away (greyed, half transparent). */
  markHerder(i: number, text: string, away: boolean): void {
    const h = this.herders[i];
    if (!h) return;
    const d = h.userData as { body: THREE.MeshLambertMaterial; noseMat: THREE.MeshLambertMaterial; arrowMat: THREE.MeshBasicMaterial; label: THREE.Sprite; text: string; away: boolean };
    if (d.text === text && d.away === away) return;
    d.text = text;
    d.away = away;
    d.body.color.setHex(away ? AWAY_COLOUR : CO_HERDER_COLOUR);
    d.body.opacity = d.noseMat.opacity = away ? 0.45 : 1;
    d.arrowMat.opacity = away ? 0.2 : 0.7;
    drawLabel(d.label, text, away);
  }



  private probe = new THREE.Vector3();

  /** How the eye sees plane point (x, y) at `height` (for the off-screen markers). */
  seen(x: number, y: number, height: number): Seen {
    this.camera.updateMatrixWorld();
    const v = this.probe.set(x, height, -y).applyMatrix4(this.camera.matrixWorldInverse);
    if (v.z >= -this.camera.near) return { x: v.x, y: v.y, behind: true };
    v.applyMatrix4(this.camera.projectionMatrix);
    return { x: v.x, y: v.y, behind: false };
  }

  /** The eye at plane (x, y), looking along yaw with pitch (radians, up positive). */
  setEye(x: number, y: number, yaw: number, pitch: number): void {
    this.camera.position.set(x, EYE_HEIGHT, -y);
    this.camera.rotation.set(pitch, -yaw, 0);
  }

  /** Fills the window: the thesis' 97.6 degrees across a window as wide as 97.6 x 60 or
   * narrower (the vertical angle grows), its 60 degrees up a wider one (the horizontal grows). */
  resize(width: number, height: number): { w: number; h: number } {
    const w = Math.max(1, Math.round(width)), h = Math.max(1, Math.round(height));
    this.camera.aspect = w / h;
    this.camera.fov = verticalFov(w / h);
    this.camera.updateProjectionMatrix();
    this.renderer.setSize(w, h, true);
    return { w, h };
  }

  render(): void {
    for (const c of this.cows) {
      const s = this.readableCows ? cowScale(c.position.distanceTo(this.camera.position), this.camera.fov) : 1;
      c.scale.setScalar(s);
    }
    this.renderer.render(this.scene, this.camera);
  }
}
