// Babylon.js' view of a skinned glTF: what a Babylon-based web viewer or game draws.
//
//   node tools/babylon_skin.mjs FILE.glb --times t1,t2,... --out OUT.json
//
// Loads the file with Babylon.js' own glTF loader (@babylonjs/loaders) on a NullEngine,
// plays its first animation group to each time in seconds and writes every skinned mesh's
// CPU-skinned vertex positions (AbstractMesh.getPositionData with the skeleton and morphs
// applied) and its skeleton's bone origins, in glTF's own right-handed axes (Babylon's
// loader hangs the scene under a `__root__` node that flips Z; its inverse is undone):
//
//   {"file", "times": [T], "animation_groups": [{"name", "from", "to", "fps"}],
//    "meshes": [{"name", "vertices": V, "positions": [T arrays of 3V]}],
//    "bones": [{"name", "positions": [T arrays of 3]}]}
//
// KHR_gaussian_splatting is switched off: Babylon draws splats through a Web Worker that plain
// node lacks, and the splats are not what this reads.
import { readFileSync, writeFileSync } from 'node:fs';
import { FreeCamera, LoadAssetContainerAsync, Matrix, NullEngine, Scene, Vector3 } from '@babylonjs/core';
import '@babylonjs/loaders/glTF/index.js';

function fail(message) {
  process.stderr.write(`babylon_skin: ${message}\n`);
  process.exit(2);
}

const argv = process.argv.slice(2);
const args = { file: null, times: null, out: null };
for (let i = 0; i < argv.length; i++) {
  const a = argv[i];
  if (a === '--times' || a === '--out') {
    if (i + 1 >= argv.length) fail(`${a} needs a value`);
    args[a.slice(2)] = argv[++i];
  } else if (a.startsWith('--')) {
    fail(`unknown option ${a}`);
  } else {
    args.file = a;
  }
}
if (!args.file || !args.times || !args.out) fail('usage: babylon_skin.mjs FILE.glb --times t1,t2 --out OUT.json');
const times = args.times.split(',').map(Number);
if (times.some((t) => !Number.isFinite(t))) fail(`--times ${args.times}: not numbers`);

// Babylon logs to the console: keep stdout clean for callers that read it.
console.log = () => {};
const engine = new NullEngine();
const scene = new Scene(engine);
new FreeCamera('camera', new Vector3(0, 0, -5), scene);
let container;
try {
  container = await LoadAssetContainerAsync(new Uint8Array(readFileSync(args.file)), scene, {
    pluginExtension: '.glb',
    pluginOptions: { gltf: { extensionOptions: { KHR_gaussian_splatting: { enabled: false } } } },
  });
} catch (e) {
  fail(`${args.file}: ${e.message}`);
}
container.addAllToScene();
const root = scene.meshes.find((m) => m.name === '__root__');
const toGltf = () => (root ? Matrix.Invert(root.computeWorldMatrix(true)) : Matrix.Identity());
const group = scene.animationGroups[0];
const fps = group?.targetedAnimations[0]?.animation.framePerSecond ?? 60;
const skinned = scene.meshes.filter((m) => m.skeleton && m.getTotalVertices() > 0);
const out = {
  file: args.file,
  times,
  animation_groups: scene.animationGroups.map((g) => ({ name: g.name, from: g.from, to: g.to, fps })),
  meshes: skinned.map((m) => ({ name: m.name, vertices: m.getTotalVertices(), positions: [] })),
  bones: (skinned[0]?.skeleton.bones ?? []).map((b) => ({ name: b.name, positions: [] })),
};
if (group) {
  group.start(false);
  group.pause();
}
for (const t of times) {
  if (group) group.goToFrame(t * fps);
  scene.render();
  const inv = toGltf();
  skinned.forEach((m, k) => {
    const rel = m.computeWorldMatrix(true).multiply(inv);
    const p = m.getPositionData(true, true);
    const flat = new Array(p.length);
    const v = new Vector3();
    for (let i = 0; i < p.length; i += 3) {
      Vector3.TransformCoordinatesFromFloatsToRef(p[i], p[i + 1], p[i + 2], rel, v);
      flat[i] = v.x;
      flat[i + 1] = v.y;
      flat[i + 2] = v.z;
    }
    out.meshes[k].positions.push(flat);
  });
  (skinned[0]?.skeleton.bones ?? []).forEach((b, k) => {
    const node = b.getTransformNode();
    const w = node ? node.computeWorldMatrix(true) : b.getAbsoluteMatrix();
    const o = Vector3.TransformCoordinates(Vector3.Zero(), w.multiply(inv));
    out.bones[k].positions.push([o.x, o.y, o.z]);
  });
}
writeFileSync(args.out, JSON.stringify(out));
