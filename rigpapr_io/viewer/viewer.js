// rigpapr view: play a RigPAPR .glb's skinned triangle proxy with three.js.
//
// Query parameters (all optional):
//   asset=URL      the .glb (default /asset.glb, served by `rigpapr view`)
//   cam=JSON       a pinhole camera in the project's convention (docs/conventions.md):
//                  {"w","h","fx","fy","cx","cy","near","far","m": cam_to_world, 16 numbers row-major}
//                  (default: /camera.json from the server, the asset's driving camera; else a
//                  camera that frames the bounding box)
//   exact=1        canvas exactly w x h CSS pixels at device pixel ratio 1, no UI, no orbit
//                  controls, no anti-aliasing: the pixels follow the camera's intrinsics exactly
//   frame=N clip=I start at frame N of clip I (paused); without frame the clip plays
//   skeleton=0     hide the SkeletonHelper;  points=1 show the (unskinned) POINTS primitive
//   capture=1      render, then POST the canvas as PNG to /capture (used by --frame-png)
//
// window.rigpapr (for tests and scripts): ready (a Promise resolved with info()), setFrame(n),
// setClip(i | name), play(), pause(), info(), render(), error (a string once something failed).
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const EXTRAS_KEY = "RIGPAPR_point_cloud";
const params = new URLSearchParams(location.search);
const exact = params.get("exact") === "1";
const stageEl = document.getElementById("stage");
const messageEl = document.getElementById("message");
if (exact) document.body.classList.add("exact");
if (params.get("ui") === "0") document.body.classList.add("noui");

let resolveReady, rejectReady;
const api = {
  ready: new Promise((res, rej) => { resolveReady = res; rejectReady = rej; }),
  error: null,
};
window.rigpapr = api;

function fail(err) {
  const msg = `rigpapr view: ${err && err.message ? err.message : err}`;
  api.error = msg;
  messageEl.textContent = msg;
  document.body.dataset.error = "1";
  console.error(msg);
  rejectReady(new Error(msg));
}

/** A PerspectiveCamera whose projection comes from pinhole intrinsics (fx, fy, cx, cy in pixels,
 *  principal point anywhere, pixel centres at +0.5, v down), not from fov/aspect. */
class IntrinsicCamera extends THREE.PerspectiveCamera {
  setIntrinsics(k) {
    this.k = k;
    this.near = k.near;
    this.far = k.far;
    this.updateProjectionMatrix();
  }
  updateProjectionMatrix() {
    if (!this.k) return super.updateProjectionMatrix();
    const { w, h, fx, fy, cx, cy, near: n, far: f } = this.k;
    this.projectionMatrix.set(
      (2 * fx) / w, 0, 1 - (2 * cx) / w, 0,
      0, (2 * fy) / h, (2 * cy) / h - 1, 0,
      0, 0, -(f + n) / (f - n), (-2 * f * n) / (f - n),
      0, 0, -1, 0);
    this.projectionMatrixInverse.copy(this.projectionMatrix).invert();
  }
}

function checkCamera(c, where) {
  const need = ["w", "h", "fx", "fy", "cx", "cy", "m"];
  for (const k of need) if (!(k in c)) throw new Error(`${where}: camera lacks '${k}' (expected ${need.join(", ")})`);
  if (!Array.isArray(c.m) || c.m.length !== 16 || !c.m.every(Number.isFinite))
    throw new Error(`${where}: camera 'm' must be 16 finite numbers (cam_to_world, row-major)`);
  for (const k of ["w", "h", "fx", "fy"]) if (!(c[k] > 0)) throw new Error(`${where}: camera '${k}' must be > 0`);
  return { near: 1e-3, far: 1e6, ...c };
}

async function cameraSpec() {
  if (params.has("cam")) return checkCamera(JSON.parse(params.get("cam")), "query parameter cam");
  try {
    const r = await fetch("/camera.json");
    if (r.ok) {
      const c = await r.json();
      if (c) return checkCamera(c, "/camera.json");
    }
  } catch (e) { /* no server camera: frame the bounding box */ }
  return null;
}

function framingCamera(box, w, h) {
  const size = box.getSize(new THREE.Vector3());
  const center = box.getCenter(new THREE.Vector3());
  const fy = 0.5 * h / Math.tan(0.5 * THREE.MathUtils.degToRad(40));
  const radius = 0.5 * size.length();
  const dist = radius * Math.max(2 * fy / h, 2 * fy / w) + radius;
  const eye = center.clone().add(new THREE.Vector3(0, 0, dist));
  const m = new THREE.Matrix4().makeTranslation(eye.x, eye.y, eye.z);
  return { w, h, fx: fy, fy, cx: w / 2, cy: h / 2, near: dist * 1e-3, far: dist * 10, m: m.clone().transpose().toArray() };
}

async function main() {
  const assetUrl = params.get("asset") || "/asset.glb";
  const gltf = await new GLTFLoader().loadAsync(assetUrl);
  const ext = (gltf.parser.json.extras || {})[EXTRAS_KEY] || null;

  const scene = new THREE.Scene();
  scene.background = new THREE.Color(1, 1, 1);
  scene.add(gltf.scene);
  const skinned = [];
  const points = [];
  gltf.scene.traverse((o) => {
    if (o.isSkinnedMesh) { skinned.push(o); o.frustumCulled = false; }
    if (o.isPoints) points.push(o);
  });
  const showPoints = params.get("points") === "1";
  for (const p of points) p.visible = showPoints;
  if (skinned.length === 0)
    messageEl.textContent = "no skinned mesh in this file (written with proxy=False?): three.js cannot animate POINTS";

  const helper = new THREE.SkeletonHelper(gltf.scene);
  helper.visible = params.get("skeleton") !== "0";
  scene.add(helper);

  // clips: frame rate and count from the RigPAPR extras, else 30 fps over the clip's duration
  const clips = gltf.animations.map((a, i) => {
    const meta = ext && ext.animations && ext.animations[i];
    const fps = meta && meta.fps > 0 ? meta.fps : 30;
    const frames = meta && meta.frames > 0 ? meta.frames : Math.round(a.duration * fps) + 1;
    return { name: a.name || `clip${i}`, fps, frames, clip: a };
  });
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const actions = clips.map((c) => mixer.clipAction(c.clip));

  // camera and canvas
  const bbox = new THREE.Box3();
  for (const s of skinned.length ? skinned : points) bbox.expandByObject(s);
  let spec = await cameraSpec();
  if (!spec) spec = framingCamera(bbox, 960, 640);
  const renderer = new THREE.WebGLRenderer({ antialias: !exact, preserveDrawingBuffer: true });
  // COLOR_0 is linear (glTF 2.0, conventions.md): encode to sRGB for the screen as glTF viewers do
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  renderer.toneMapping = THREE.NoToneMapping;
  renderer.setPixelRatio(exact ? 1 : window.devicePixelRatio || 1);
  stageEl.appendChild(renderer.domElement);
  const camera = new IntrinsicCamera();
  camera.matrix.set(...spec.m);
  camera.matrix.decompose(camera.position, camera.quaternion, camera.scale);
  camera.scale.set(1, 1, 1);
  camera.updateMatrixWorld(true);

  function layout() {
    let s = 1;
    if (!exact) {
      const r = stageEl.getBoundingClientRect();
      s = Math.max(0.05, Math.min(r.width / spec.w, r.height / spec.h));
    }
    const w = Math.max(1, Math.round(spec.w * s));
    const h = Math.max(1, Math.round(spec.h * s));
    renderer.setSize(w, h);
    const sx = w / spec.w, sy = h / spec.h;
    camera.setIntrinsics({ w, h, fx: spec.fx * sx, fy: spec.fy * sy, cx: spec.cx * sx, cy: spec.cy * sy,
                           near: spec.near, far: spec.far });
  }
  layout();

  let controls = null;
  if (!exact) {
    const fwd = new THREE.Vector3(0, 0, -1).applyQuaternion(camera.quaternion);
    const center = bbox.isEmpty() ? new THREE.Vector3() : bbox.getCenter(new THREE.Vector3());
    const dist = Math.max(1e-6, center.clone().sub(camera.position).dot(fwd));
    controls = new OrbitControls(camera, renderer.domElement);
    controls.target.copy(camera.position).addScaledVector(fwd, dist);
    controls.update();
    controls.addEventListener("change", () => render());
    window.addEventListener("resize", () => { layout(); render(); });
  }

  // state
  let clipIndex = -1, frame = 0, playing = false, time = 0, last = null;
  const playBtn = document.getElementById("play");
  const slider = document.getElementById("frame");
  const statusEl = document.getElementById("status");
  const clipSel = document.getElementById("clip");
  clips.forEach((c, i) => clipSel.add(new Option(`${c.name} (${c.frames} @ ${c.fps} fps)`, String(i))));
  clipSel.style.display = clips.length > 1 ? "" : "none";

  function render() {
    renderer.render(scene, camera);
  }
  function applyTime(t) {
    if (clipIndex < 0) return;
    const a = actions[clipIndex];
    a.time = t;
    mixer.update(0);
    gltf.scene.updateMatrixWorld(true);
  }
  function showFrame(n) {
    const c = clips[clipIndex];
    frame = n;
    slider.value = String(n);
    statusEl.textContent = `frame ${n} / ${c ? c.frames - 1 : 0}`;
  }
  function setFrame(n) {
    if (clipIndex < 0) throw new Error("the file has no animation");
    const c = clips[clipIndex];
    if (!Number.isInteger(n) || n < 0 || n >= c.frames)
      throw new Error(`frame ${n} outside 0..${c.frames - 1} of clip '${c.name}'`);
    time = n / c.fps;
    applyTime(time);
    showFrame(n);
    render();
    return info();
  }
  function setClip(which) {
    const i = typeof which === "string" ? clips.findIndex((c) => c.name === which) : which;
    if (!(i >= 0 && i < clips.length)) throw new Error(`no clip ${which}; clips: ${clips.map((c) => c.name)}`);
    for (const a of actions) a.stop();
    clipIndex = i;
    const a = actions[i];
    a.reset();
    a.setLoop(THREE.LoopRepeat, Infinity);
    a.play();
    clipSel.value = String(i);
    slider.max = String(clips[i].frames - 1);
    return setFrame(0);
  }
  function play() { playing = clipIndex >= 0; last = null; playBtn.textContent = playing ? "Pause" : "Play"; return info(); }
  function pause() { playing = false; playBtn.textContent = "Play"; return info(); }
  function info() {
    return {
      clips: clips.map((c) => ({ name: c.name, frames: c.frames, fps: c.fps })),
      clip: clipIndex, frame, playing,
      skinnedMeshes: skinned.length, points: points.length,
      bones: skinned.length ? skinned[0].skeleton.bones.length : 0,
      skeletonHelperBones: helper.bones.length, skeletonVisible: helper.visible,
      canvas: [renderer.domElement.width, renderer.domElement.height],
      threeRevision: THREE.REVISION,
      slider: { min: Number(slider.min), max: Number(slider.max), value: Number(slider.value) },
      clipOptions: clipSel.options.length,
    };
  }

  function tick(now) {
    requestAnimationFrame(tick);
    if (!playing) return;
    if (last !== null) {
      const c = clips[clipIndex];
      const duration = (c.frames - 1) / c.fps;
      time += (now - last) / 1000;
      if (duration > 0) time %= duration + 1 / c.fps; else time = 0;
      applyTime(Math.min(time, duration));
      showFrame(Math.min(c.frames - 1, Math.floor(time * c.fps + 1e-6)));
      render();
    }
    last = now;
  }

  playBtn.addEventListener("click", () => (playing ? pause() : play()));
  slider.addEventListener("input", () => { pause(); setFrame(Number(slider.value)); });
  clipSel.addEventListener("change", () => { const p = playing; setClip(Number(clipSel.value)); if (p) play(); });
  document.getElementById("skeleton").checked = helper.visible;
  document.getElementById("skeleton").addEventListener("change", (e) => { helper.visible = e.target.checked; render(); });
  document.getElementById("points").checked = showPoints;
  document.getElementById("points").addEventListener("change", (e) => { for (const p of points) p.visible = e.target.checked; render(); });

  Object.assign(api, { setFrame, setClip, play, pause, info, render, renderer, scene, camera });
  if (clips.length) {
    setClip(Math.min(Number(params.get("clip") || 0), clips.length - 1));
    if (params.has("frame")) setFrame(Number(params.get("frame")));
    else if (!exact) play();
  } else {
    render();
  }
  requestAnimationFrame(tick);
  document.body.dataset.ready = "1";
  resolveReady(info());

  if (params.get("capture") === "1") {
    render();
    const png = await new Promise((res) => renderer.domElement.toBlob(res, "image/png"));
    await fetch("/capture", { method: "POST", headers: { "Content-Type": "image/png" }, body: png });
  }
}

main().catch(async (err) => {
  fail(err);
  if (params.get("capture") === "1") {
    await fetch("/capture-error", { method: "POST", headers: { "Content-Type": "text/plain" }, body: String(api.error) });
  }
});
