// Independent skinning reference: what a three.js web viewer draws for a skinned glTF.
//
//   node tools/three_skin.mjs FILE.glb|FILE.gltf [--clip NAME|INDEX] --times t1,t2,... --out OUT.json
//
// Loads the file with three.js' own GLTFLoader in plain node (images and textures are dropped
// first: node has no image decoder and skinning never needs them), plays one clip with an
// AnimationMixer at each absolute time in seconds, and writes the skinned vertex positions of
// every skinned mesh in world space (SkinnedMesh.getVertexPosition, then matrixWorld):
//
//   {"file": ..., "clip": {"index", "name", "duration"} | null, "times": [T],
//    "meshes": [{"name", "mesh", "primitive", "vertices": V,
//                "positions": [T arrays of 3V numbers, x y z per vertex],
//                "joint_names": [J], "joint_positions": [T arrays of 3J numbers]}]}
//
// joint_positions are the world origins of the skin's joints (skeleton.bones, skin order).
//
// Meshes come in (glTF mesh index, primitive index) order. GLTFLoader renormalises skin
// weights on load (SkinnedMesh.normalizeSkinWeights), as riggs' reader does. The clip plays
// LoopOnce so t = duration shows the last key instead of wrapping to the first.
// glTF requires unit rotation keys, but files break it (SimpleSkin's are rounded to 3 digits,
// norm 0.99985); three.js would slerp and compose them as given, skewing the pose by 1e-4 of
// the diagonal. So linear/step rotation keys are normalised on load, as riggs and VTK do;
// "normalised_rotation_keys" in the output counts the keys that were off
// unit length by more than 1e-6.
import { readFileSync, writeFileSync } from 'node:fs';
import { dirname, resolve } from 'node:path';
import { AnimationMixer, LoopOnce } from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

function fail(message) {
  process.stderr.write(`three_skin: ${message}\n`);
  process.exit(2);
}

function parseArgs(argv) {
  const args = { file: null, clip: null, times: null, out: null };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    const value = () => {
      if (i + 1 >= argv.length) fail(`${a} needs a value`);
      return argv[++i];
    };
    if (a === '--clip') args.clip = value();
    else if (a === '--times') args.times = value();
    else if (a === '--out') args.out = value();
    else if (a === '-h' || a === '--help') {
      process.stdout.write(
        'usage: node tools/three_skin.mjs FILE.glb|.gltf [--clip NAME|INDEX] --times t1,t2,... --out OUT.json\n');
      process.exit(0);
    } else if (a.startsWith('--')) fail(`unknown option ${a}`);
    else if (args.file === null) args.file = a;
    else fail(`unexpected argument ${a}`);
  }
  if (args.file === null) fail('no input file');
  if (args.times === null) fail('--times is required');
  if (args.out === null) fail('--out is required');
  const times = args.times.split(',').filter((s) => s.trim() !== '').map(Number);
  if (times.length === 0 || times.some((t) => !Number.isFinite(t))) fail(`bad --times "${args.times}"`);
  args.times = times;
  return args;
}

// Reads .glb or .gltf into a glTF JSON object plus one binary body: every buffer (GLB BIN
// chunk, data URI or sidecar file) is packed into that body, so GLTFLoader parses a GLB from
// memory and never goes through its fetch-based file loader, which plain node lacks.
function readGltf(file) {
  let bytes;
  try {
    bytes = readFileSync(file);
  } catch (e) {
    fail(`${file}: cannot read: ${e.message}`);
  }
  let json;
  let bin = null;
  if (bytes.length >= 12 && bytes.readUInt32LE(0) === 0x46546c67) {
    // GLB: 12-byte header, then chunks (length, type, data); JSON first, optional BIN second.
    let offset = 12;
    while (offset + 8 <= bytes.length) {
      const length = bytes.readUInt32LE(offset);
      const type = bytes.readUInt32LE(offset + 4);
      const start = offset + 8;
      if (start + length > bytes.length) fail(`${file}: GLB chunk at byte ${offset} runs past the end`);
      const data = bytes.subarray(start, start + length);
      if (type === 0x4e4f534a) json = JSON.parse(data.toString('utf8'));
      else if (type === 0x004e4942 && bin === null) bin = data;
      offset = start + length;
    }
    if (json === undefined) fail(`${file}: GLB has no JSON chunk`);
  } else {
    try {
      json = JSON.parse(bytes.toString('utf8'));
    } catch (e) {
      fail(`${file}: not JSON: ${e.message}`);
    }
  }
  const contents = (json.buffers || []).map((buffer, i) => {
    if (buffer.uri === undefined) {
      if (bin === null) fail(`${file}: buffer ${i} refers to a missing GLB BIN chunk`);
      return bin;
    }
    if (buffer.uri.startsWith('data:')) {
      const comma = buffer.uri.indexOf(',');
      if (comma < 0 || !buffer.uri.slice(0, comma).endsWith(';base64')) fail(`${file}: buffer ${i}: unsupported data URI`);
      return Buffer.from(buffer.uri.slice(comma + 1), 'base64');
    }
    const path = resolve(dirname(file), decodeURIComponent(buffer.uri));
    try {
      return readFileSync(path);
    } catch (e) {
      fail(`${file}: buffer ${i} (${path}): ${e.message}`);
    }
  });
  // Pack buffers at 16-byte aligned starts so every accessor stays aligned.
  const starts = [];
  let size = 0;
  for (const c of contents) {
    starts.push(size);
    size = Math.ceil((size + c.length) / 16) * 16;
  }
  const body = Buffer.alloc(size);
  contents.forEach((c, i) => c.copy(body, starts[i]));
  for (const view of json.bufferViews || []) {
    view.byteOffset = (view.byteOffset || 0) + starts[view.buffer];
    view.buffer = 0;
  }
  json.buffers = contents.length > 0 ? [{ byteLength: size }] : [];
  return { json, body };
}

// Builds a GLB container (header, JSON chunk padded with spaces, BIN chunk padded with zeros).
function toGlb(json, body) {
  const text = Buffer.from(JSON.stringify(json), 'utf8');
  const jsonPad = Buffer.alloc((4 - (text.length % 4)) % 4, 0x20);
  const jsonChunk = Buffer.concat([text, jsonPad]);
  const binChunk = Buffer.concat([body, Buffer.alloc((4 - (body.length % 4)) % 4)]);
  const parts = [];
  const header = Buffer.alloc(12);
  const total = 12 + 8 + jsonChunk.length + (binChunk.length > 0 ? 8 + binChunk.length : 0);
  header.writeUInt32LE(0x46546c67, 0);
  header.writeUInt32LE(2, 4);
  header.writeUInt32LE(total, 8);
  parts.push(header);
  const chunkHeader = (length, type) => {
    const h = Buffer.alloc(8);
    h.writeUInt32LE(length, 0);
    h.writeUInt32LE(type, 4);
    return h;
  };
  parts.push(chunkHeader(jsonChunk.length, 0x4e4f534a), jsonChunk);
  if (binChunk.length > 0) parts.push(chunkHeader(binChunk.length, 0x004e4942), binChunk);
  const glb = Buffer.concat(parts);
  return glb.buffer.slice(glb.byteOffset, glb.byteOffset + glb.byteLength);
}

// Removes images, textures and every material reference to them.
function dropTextures(json) {
  delete json.images;
  delete json.textures;
  delete json.samplers;
  const strip = (value) => {
    if (Array.isArray(value)) {
      value.forEach(strip);
    } else if (value !== null && typeof value === 'object') {
      for (const key of Object.keys(value)) {
        const v = value[key];
        if (/texture$/i.test(key) && v !== null && typeof v === 'object' && 'index' in v) delete value[key];
        else strip(v);
      }
    }
  };
  strip(json.materials || []);
  const isTextureExt = (name) => /texture/i.test(name);
  if (json.extensionsUsed) json.extensionsUsed = json.extensionsUsed.filter((n) => !isTextureExt(n));
  if (json.extensionsRequired) json.extensionsRequired = json.extensionsRequired.filter((n) => !isTextureExt(n));
}

// Makes every linear/step quaternion key of the clip unit length; returns how many changed.
// Cubic-spline tracks hold tangents too and three's cubic quaternion interpolant normalises
// its result, so they are left alone.
function normaliseRotationKeys(clip) {
  let changed = 0;
  for (const track of clip.tracks) {
    if (!track.name.endsWith('.quaternion')) continue;
    if (track.createInterpolant && track.createInterpolant.isInterpolantFactoryMethodGLTFCubicSpline) continue;
    const v = track.values;
    for (let i = 0; i + 4 <= v.length; i += 4) {
      const n = Math.hypot(v[i], v[i + 1], v[i + 2], v[i + 3]);
      if (n > 0) {
        v[i] /= n;
        v[i + 1] /= n;
        v[i + 2] /= n;
        v[i + 3] /= n;
        if (Math.abs(n - 1) > 1e-6) changed++;
      }
    }
  }
  return changed;
}

function pickClip(animations, clip, file) {
  if (animations.length === 0) {
    if (clip !== null) fail(`${file}: has no animations, cannot pick clip ${clip}`);
    return null;
  }
  if (clip === null) return 0;
  if (/^\d+$/.test(clip)) {
    const index = Number(clip);
    if (index >= animations.length) fail(`${file}: clip index ${index} out of range (${animations.length} clips)`);
    return index;
  }
  const index = animations.findIndex((a) => a.name === clip);
  if (index < 0) fail(`${file}: no clip named "${clip}" (have ${animations.map((a) => a.name).join(', ')})`);
  return index;
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  const { json, body } = readGltf(args.file);
  dropTextures(json);
  const gltf = await new GLTFLoader().parseAsync(toGlb(json, body), '');
  const root = gltf.scene;

  const skinned = [];
  root.traverse((o) => {
    if (o.isSkinnedMesh) {
      const assoc = gltf.parser.associations.get(o) || {};
      skinned.push({ object: o, mesh: assoc.meshes ?? -1, primitive: assoc.primitives ?? -1 });
    }
  });
  skinned.sort((a, b) => a.mesh - b.mesh || a.primitive - b.primitive);
  if (skinned.length === 0) fail(`${args.file}: no skinned mesh`);

  const clipIndex = pickClip(gltf.animations, args.clip, args.file);
  const normalised = clipIndex === null ? 0 : normaliseRotationKeys(gltf.animations[clipIndex]);
  let mixer = null;
  let action = null;
  if (clipIndex !== null) {
    mixer = new AnimationMixer(root);
    action = mixer.clipAction(gltf.animations[clipIndex]);
    action.setLoop(LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
  }

  const out = skinned.map((s) => ({
    name: s.object.name,
    mesh: s.mesh,
    primitive: s.primitive,
    vertices: s.object.geometry.attributes.position.count,
    positions: [],
    joint_names: s.object.skeleton.bones.map((b) => b.name),
    joint_positions: [],
  }));
  for (const t of args.times) {
    if (action !== null) {
      // Pose at absolute time t: set the action's clock directly and evaluate with a zero step,
      // so a clamp at the end (which pauses the action) never carries over to the next time.
      action.paused = false;
      action.enabled = true;
      action.time = t;
      mixer.update(0);
    }
    root.updateMatrixWorld(true);
    skinned.forEach((s, k) => {
      const mesh = s.object;
      const n = mesh.geometry.attributes.position.count;
      const flat = new Array(3 * n);
      const v = mesh.position.clone();
      for (let i = 0; i < n; i++) {
        mesh.getVertexPosition(i, v);
        v.applyMatrix4(mesh.matrixWorld);
        flat[3 * i] = v.x;
        flat[3 * i + 1] = v.y;
        flat[3 * i + 2] = v.z;
      }
      out[k].positions.push(flat);
      const bones = mesh.skeleton.bones;
      const joints = new Array(3 * bones.length);
      bones.forEach((bone, j) => {
        v.setFromMatrixPosition(bone.matrixWorld);
        joints[3 * j] = v.x;
        joints[3 * j + 1] = v.y;
        joints[3 * j + 2] = v.z;
      });
      out[k].joint_positions.push(joints);
    });
  }

  const clip = clipIndex === null ? null : {
    index: clipIndex,
    name: gltf.animations[clipIndex].name,
    duration: gltf.animations[clipIndex].duration,
  };
  writeFileSync(args.out, JSON.stringify({
    file: args.file, clip, normalised_rotation_keys: normalised, times: args.times, meshes: out,
  }));
}

main().catch((e) => fail(`${e && e.stack ? e.stack : e}`));
