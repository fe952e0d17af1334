// In the page of tools/babylon_splats.html. Query: w, h (pixels), eye, target (x,y,z in the
// glTF's right-handed axes), fov (horizontal, radians), time (seconds into the first clip),
// bg (r,g,b in [0, 1]). Posts {"png": data URL, "splats": count} or {"error"} to /result.
import { Camera, Color4, Engine, FreeCamera, LoadAssetContainerAsync, Scene, Vector3 } from '@babylonjs/core';
import '@babylonjs/loaders/glTF/index.js';

const post = (body) => fetch('/result', { method: 'POST', body: JSON.stringify(body) });
const nums = (q, key) => q.get(key).split(',').map(Number);

async function main() {
  const q = new URLSearchParams(location.search);
  const [w, h] = [Number(q.get('w')), Number(q.get('h'))];
  const canvas = document.getElementById('view');
  canvas.width = w;
  canvas.height = h;
  canvas.style.width = `${w}px`;
  canvas.style.height = `${h}px`;
  const engine = new Engine(canvas, false, { preserveDrawingBuffer: true, antialias: false }, false);
  engine.setHardwareScalingLevel(1);
  const scene = new Scene(engine);
  // glTF's own axes: the loader then adds no Z flip under its root node.
  scene.useRightHandedSystem = true;
  const [r, g, b] = nums(q, 'bg');
  scene.clearColor = new Color4(r, g, b, 1);
  const cam = new FreeCamera('view', new Vector3(...nums(q, 'eye')), scene);
  cam.upVector = new Vector3(0, 1, 0);
  cam.setTarget(new Vector3(...nums(q, 'target')));
  cam.fovMode = Camera.FOVMODE_HORIZONTAL_FIXED;
  cam.fov = Number(q.get('fov'));
  cam.minZ = 0.001;
  cam.maxZ = 1000;
  const bytes = new Uint8Array(await (await fetch('/asset.glb')).arrayBuffer());
  const container = await LoadAssetContainerAsync(bytes, scene, { pluginExtension: '.glb' });
  container.addAllToScene();
  const splats = scene.meshes.filter((m) => m.getClassName() === 'GaussianSplattingMesh');
  // Only the splats are compared: the skinned proxy mesh is hidden.
  scene.meshes.filter((m) => !splats.includes(m)).forEach((m) => { m.isVisible = false; });
  const group = scene.animationGroups[0];
  if (group) {
    const fps = group.targetedAnimations[0]?.animation.framePerSecond ?? 60;
    group.start(false);
    group.pause();
    group.goToFrame(Number(q.get('time')) * fps);
  }
  // Splats are depth-sorted on a worker after each move: render until the sort settles.
  const frames = Number(q.get('frames') ?? 60);
  for (let i = 0; i < frames; i++) {
    scene.render();
    await new Promise((done) => setTimeout(done, 50));
  }
  const count = splats.reduce((n, m) => n + (m.splatCount ?? m.vertexCount ?? 0), 0);
  await post({ png: canvas.toDataURL('image/png'), splats: count, meshes: splats.length });
}

main().catch((e) => post({ error: `${e?.message ?? e}\n${e?.stack ?? ''}` }));
