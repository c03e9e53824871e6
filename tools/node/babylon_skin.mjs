// Load a .glb with Babylon.js (NullEngine, @babylonjs/loaders glTF 2.0), play one animation group
// to given times and print, per skinned mesh, the vertex positions Babylon's own CPU skinning
// gives (AbstractMesh.getPositionData(applySkeleton=true), the path picking and bounding boxes use;
// it applies the same bone matrices and influences as the GPU shader), plus the bone world matrices.
//
// Babylon is left-handed: its glTF loader puts the scene under a "__root__" node that mirrors Z.
// Everything printed is brought back to glTF scene coordinates by the inverse of that root's
// world matrix, so it can be compared with the asset directly.
//
// Usage: node babylon_skin.mjs FILE.glb CLIP_INDEX TIME [TIME ...]
// Output (stdout, JSON):
//   {"babylonVersion", "animationGroups": [names], "rootWorld": [16] (column-major, Babylon's),
//    "meshes": [{"name", "vertices", "hasSkeleton", "bones", "numBoneInfluencers", "fillMode",
//                "computeBonesUsingShaders", "attributes": [kinds],
//                "positions": [[vertices*3 floats] per time]}],
//    "times": [...], "boneWorld": {"names": [...], "matrices": [[bones*16, column-major] per time]}}
import fs from "node:fs";
import path from "node:path";

import { NullEngine, Scene, ImportMeshAsync, Matrix, Vector3, Engine, Logger } from "@babylonjs/core";
import "@babylonjs/loaders/glTF/2.0/index.js";

const TARGET_FPS = 60; // the loader's key frame rate: babylon frame = glTF time * TARGET_FPS

const [file, clipArg, ...timeArgs] = process.argv.slice(2);
if (!file || clipArg === undefined || timeArgs.length === 0) {
  console.error("usage: node babylon_skin.mjs FILE.glb CLIP_INDEX TIME [TIME ...]");
  process.exit(2);
}
Logger.LogLevels = Logger.ErrorLogLevel; // keep stdout for the JSON
const bytes = new Uint8Array(fs.readFileSync(path.resolve(file)));

const engine = new NullEngine();
const scene = new Scene(engine);
const result = await ImportMeshAsync(bytes, scene, {
  pluginExtension: ".glb",
  pluginOptions: { gltf: { targetFps: TARGET_FPS, animationStartMode: 0 /* NONE */ } },
});

const groups = result.animationGroups;
const clip = Number(clipArg);
if (!(clip >= 0 && clip < groups.length)) {
  console.error(`no animation ${clipArg}; Babylon made ${groups.length} animation groups`);
  process.exit(3);
}
for (const g of groups) g.stop();
const group = groups[clip];

const root = result.meshes.find((m) => m.name === "__root__") ?? null;
const meshes = result.meshes.filter((m) => m.getTotalVertices && m.getTotalVertices() > 0);
if (meshes.length === 0) {
  console.error("Babylon loaded no mesh with vertices");
  process.exit(3);
}
const skeletons = [...new Set(meshes.map((m) => m.skeleton).filter((s) => s))];

function colMajor(m) {
  return Array.from(m.toArray()); // Babylon stores row-vector matrices row-major == column-vector column-major
}

const out = {
  babylonVersion: Engine.Version,
  animationGroups: groups.map((g) => g.name),
  times: timeArgs.map(Number),
  meshes: meshes.map((m) => ({
    name: m.name,
    vertices: m.getTotalVertices(),
    hasSkeleton: !!m.skeleton,
    bones: m.skeleton ? m.skeleton.bones.length : 0,
    numBoneInfluencers: m.numBoneInfluencers,
    fillMode: m.material ? m.material.fillMode : null,
    computeBonesUsingShaders: m.computeBonesUsingShaders,
    attributes: m.getVerticesDataKinds(),
    positions: [],
  })),
  rootWorld: null,
  boneWorld: { names: skeletons.length ? skeletons[0].bones.map((b) => b.name) : [], matrices: [] },
};

group.start(false, 1.0, group.from, group.to);
group.pause();
const v = new Vector3();
for (const t of out.times) {
  group.goToFrame(t * TARGET_FPS);
  scene.incrementRenderId();
  for (const n of scene.transformNodes) n.computeWorldMatrix(true);
  for (const m of scene.meshes) m.computeWorldMatrix(true);
  for (const s of skeletons) s.prepare(true);
  const rootWorld = root ? root.getWorldMatrix().clone() : Matrix.Identity();
  const toGltf = rootWorld.clone().invert();
  out.rootWorld = colMajor(rootWorld);
  meshes.forEach((m, mi) => {
    const data = m.getPositionData(!!m.skeleton, false);
    // skinned vertices are in the mesh's space; the mesh's world matrix then applies (as in the shader)
    const world = m.getWorldMatrix().multiply(toGltf);
    const arr = new Array(data.length);
    for (let i = 0; i < data.length; i += 3) {
      Vector3.TransformCoordinatesFromFloatsToRef(data[i], data[i + 1], data[i + 2], world, v);
      arr[i] = v.x;
      arr[i + 1] = v.y;
      arr[i + 2] = v.z;
    }
    out.meshes[mi].positions.push(arr);
  });
  if (skeletons.length) {
    const mats = [];
    for (const b of skeletons[0].bones) {
      const tn = b.getTransformNode();
      const w = (tn ? tn.getWorldMatrix() : b.getFinalMatrix()).multiply(toGltf);
      mats.push(...colMajor(w));
    }
    out.boneWorld.matrices.push(mats);
  }
}
process.stdout.write(JSON.stringify(out));
engine.dispose();
