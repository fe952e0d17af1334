//! BVH motion capture: a HIERARCHY of ROOT/JOINT/End Site blocks with OFFSETs and
//! CHANNELS (any order of X/Y/Z position and rotation, in degrees), then MOTION with
//! `Frames:`, `Frame Time:` and one row of channel values per frame.
//!
//! Rotation channels compose in the order listed (`Zrotation Yrotation Xrotation` means
//! R = Rz * Ry * Rx acting on column vectors). A joint's local translation is its OFFSET
//! plus its position channels; the rest pose is every channel at zero.

use super::IoError;
use crate::scene::{Animation, Skeleton};
use glam::{DQuat, DVec3};
use std::path::{Path, PathBuf};

/// Largest accepted BVH file; mocap files are a few megabytes.
const MAX_FILE_BYTES: u64 = 1 << 30;
/// Largest accepted frame count.
const MAX_FRAMES: usize = 10_000_000;
/// Largest accepted joint count.
const MAX_JOINTS: usize = 10_000;

/// One animated degree of freedom of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Translation along X.
    Xposition,
    /// Translation along Y.
    Yposition,
    /// Translation along Z.
    Zposition,
    /// Rotation about X in degrees.
    Xrotation,
    /// Rotation about Y in degrees.
    Yrotation,
    /// Rotation about Z in degrees.
    Zrotation,
}

impl Channel {
    fn parse(s: &str) -> Option<Channel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }
}

/// A parsed BVH file.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// Joint names (ROOT and JOINT blocks; End Sites are not joints).
    pub names: Vec<String>,
    /// Parent of each joint, parents before children; None for roots.
    pub parents: Vec<Option<usize>>,
    /// OFFSET of each joint from its parent (from the origin for roots).
    pub offsets: Vec<[f32; 3]>,
    /// CHANNELS of each joint in file order.
    pub channels: Vec<Vec<Channel>>,
    /// End Sites: (joint they hang from, OFFSET).
    pub end_sites: Vec<(usize, [f32; 3])>,
    /// Seconds per frame.
    pub frame_time: f32,
    /// Number of frames.
    pub frames: usize,
    /// Channel values, frame-major: values[t * channel_count + c].
    pub values: Vec<f32>,
}

/// A joint hierarchy's pose at one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// Local rotation of each joint relative to its rest orientation (unit quaternions).
    pub rotations: Vec<glam::Quat>,
    /// Local translation of each joint from its parent: OFFSET + position channels.
    pub translations: Vec<glam::Vec3>,
    /// Root translation relative to the rest pose (the first root's position channels).
    pub root_translation: glam::Vec3,
}

impl Bvh {
    /// Number of joints.
    pub fn len(&self) -> usize {
        self.names.len()
    }
    /// True when there are no joints.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
    /// Values per frame.
    pub fn channel_count(&self) -> usize {
        self.channels.iter().map(Vec::len).sum()
    }
    /// Clip length in seconds from the first frame to the last.
    pub fn duration(&self) -> f32 {
        self.frame_time * self.frames.saturating_sub(1) as f32
    }
    /// Rest-pose world joint positions (all channels zero).
    pub fn rest_positions(&self) -> Vec<[f32; 3]> {
        let mut out: Vec<[f32; 3]> = Vec::with_capacity(self.len());
        for j in 0..self.len() {
            let o = self.offsets[j];
            out.push(match self.parents[j] {
                None => o,
                Some(p) => [out[p][0] + o[0], out[p][1] + o[1], out[p][2] + o[2]],
            });
        }
        out
    }
    /// The rest-pose skeleton.
    pub fn skeleton(&self) -> Skeleton {
        Skeleton {
            names: self.names.clone(),
            parents: self.parents.clone(),
            rest: self.rest_positions(),
        }
    }
    /// Local rotations, translations and root translation at frame `t` (clamped to the clip).
    pub fn pose(&self, t: usize) -> Pose {
        let t = t.min(self.frames.saturating_sub(1));
        let c = self.channel_count();
        // A clip without frames (a bare skeleton) poses as its rest pose.
        let zeros = vec![0.0; c];
        let row = self.values.get(t * c..(t + 1) * c).unwrap_or(&zeros);
        let mut k = 0;
        let mut rotations = Vec::with_capacity(self.len());
        let mut translations = Vec::with_capacity(self.len());
        let mut root_translation = glam::Vec3::ZERO;
        for j in 0..self.len() {
            let mut q = DQuat::IDENTITY;
            let mut d = DVec3::ZERO;
            for ch in &self.channels[j] {
                let v = row[k] as f64;
                k += 1;
                match ch {
                    Channel::Xposition => d.x = v,
                    Channel::Yposition => d.y = v,
                    Channel::Zposition => d.z = v,
                    Channel::Xrotation => q *= DQuat::from_rotation_x(v.to_radians()),
                    Channel::Yrotation => q *= DQuat::from_rotation_y(v.to_radians()),
                    Channel::Zrotation => q *= DQuat::from_rotation_z(v.to_radians()),
                }
            }
            if j == 0 {
                root_translation = d.as_vec3();
            }
            rotations.push(q.normalize().as_quat());
            translations.push(glam::Vec3::from(self.offsets[j]) + d.as_vec3());
        }
        Pose {
            rotations,
            translations,
            root_translation,
        }
    }
    /// World joint positions at frame `t` by forward kinematics.
    pub fn world_positions(&self, t: usize) -> Vec<[f32; 3]> {
        let pose = self.pose(t);
        let mut rot: Vec<glam::Quat> = Vec::with_capacity(self.len());
        let mut pos: Vec<glam::Vec3> = Vec::with_capacity(self.len());
        for j in 0..self.len() {
            let (r, p) = match self.parents[j] {
                None => (pose.rotations[j], pose.translations[j]),
                Some(p) => (
                    rot[p] * pose.rotations[j],
                    pos[p] + rot[p] * pose.translations[j],
                ),
            };
            rot.push(r);
            pos.push(p);
        }
        pos.into_iter().map(Into::into).collect()
    }
    /// The whole clip as an [`Animation`] (rotations about each joint's rest position,
    /// root translation = the root's position channels, and the position channels of other
    /// joints as their slides: translations in the parent's frame after the rotation).
    pub fn to_animation(&self) -> Animation {
        let mut rotations = Vec::with_capacity(self.frames * self.len());
        let mut root_translation = Vec::with_capacity(self.frames);
        let mut slides = Vec::new();
        let slid = (0..self.len()).any(|j| {
            self.parents[j].is_some()
                && self.channels[j].iter().any(|c| {
                    matches!(
                        c,
                        Channel::Xposition | Channel::Yposition | Channel::Zposition
                    )
                })
        });
        for t in 0..self.frames {
            let p = self.pose(t);
            rotations.extend(p.rotations.iter().map(|q| q.to_array()));
            root_translation.push(p.root_translation.into());
            if slid {
                slides.extend((0..self.len()).map(|j| match self.parents[j] {
                    Some(_) => (p.translations[j] - glam::Vec3::from(self.offsets[j])).into(),
                    None => [0.0; 3],
                }));
            }
        }
        Animation {
            times: (0..self.frames)
                .map(|t| t as f32 * self.frame_time)
                .collect(),
            joints: self.len(),
            rotations,
            root_translation,
            slides,
        }
    }
}

/// Reads a BVH file.
pub fn read(path: &Path) -> Result<Bvh, IoError> {
    let len = std::fs::metadata(path)
        .map_err(|e| IoError::os(path, e))?
        .len();
    if len > MAX_FILE_BYTES {
        return Err(IoError::format(
            path,
            "size",
            format!("{len} bytes is more than the {MAX_FILE_BYTES} accepted"),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    let text = String::from_utf8_lossy(&bytes);
    parse(&text, path)
}

/// Parses BVH text; `path` names the source in errors.
pub fn parse(text: &str, path: &Path) -> Result<Bvh, IoError> {
    let mut p = Parser {
        toks: text
            .lines()
            .enumerate()
            .flat_map(|(i, l)| l.split_whitespace().map(move |w| (w, i + 1)))
            .collect(),
        at: 0,
        path: path.to_path_buf(),
        last_line: text.lines().count().max(1),
    };
    let mut bvh = Bvh {
        names: Vec::new(),
        parents: Vec::new(),
        offsets: Vec::new(),
        channels: Vec::new(),
        end_sites: Vec::new(),
        frame_time: 0.0,
        frames: 0,
        values: Vec::new(),
    };
    p.expect("HIERARCHY")?;
    while p.peek() == Some("ROOT") {
        p.next()?;
        p.joint(&mut bvh, None)?;
    }
    if bvh.names.is_empty() {
        return Err(p.err_here("expected ROOT after HIERARCHY"));
    }
    p.expect("MOTION")?;
    p.expect("Frames:")?;
    let (tok, line) = p.next()?;
    let frames: usize = tok
        .parse()
        .map_err(|_| p.err(line, format!("Frames: {tok:?} is not a whole number")))?;
    if frames > MAX_FRAMES {
        return Err(p.err(
            line,
            format!("Frames: {frames} is more than the {MAX_FRAMES} accepted"),
        ));
    }
    p.expect("Frame")?;
    p.expect("Time:")?;
    let frame_time = p.number()?;
    // Stored as f32: a time that rounds to 0 or overflows there is refused too.
    if !(frame_time > 0.0 && (frame_time as f32) > 0.0 && (frame_time as f32).is_finite()) {
        return Err(p.err(
            p.toks[p.at - 1].1,
            format!("Frame Time {frame_time} is not a positive number of seconds"),
        ));
    }
    let c = bvh.channel_count();
    let need = frames * c;
    let have = p.toks.len() - p.at;
    if have < need {
        let done = have / c.max(1);
        return Err(p.err(
            p.last_line,
            format!(
                "truncated: Frames: {frames} x {c} channels needs {need} values, the file holds {have} (frame {done} is incomplete or missing)"
            ),
        ));
    }
    let mut values = Vec::with_capacity(need);
    for _ in 0..need {
        values.push(p.number()? as f32);
    }
    if let Some(&(tok, line)) = p.toks.get(p.at) {
        return Err(p.err(
            line,
            format!("{tok:?} is past the last frame: rows must hold exactly {c} values (the CHANNELS total)"),
        ));
    }
    bvh.frames = frames;
    bvh.frame_time = frame_time as f32;
    bvh.values = values;
    Ok(bvh)
}

struct Parser<'a> {
    toks: Vec<(&'a str, usize)>,
    at: usize,
    path: PathBuf,
    last_line: usize,
}

impl<'a> Parser<'a> {
    fn err(&self, line: usize, problem: impl Into<String>) -> IoError {
        IoError::format(&self.path, format!("line {line}"), problem)
    }
    fn err_here(&self, problem: &str) -> IoError {
        match self.toks.get(self.at) {
            Some(&(t, l)) => self.err(l, format!("{problem}, found {t:?}")),
            None => self.err(
                self.last_line,
                format!("{problem}, but the file ends (truncated?)"),
            ),
        }
    }
    fn peek(&self) -> Option<&'a str> {
        self.toks.get(self.at).map(|t| t.0)
    }
    fn next(&mut self) -> Result<(&'a str, usize), IoError> {
        let t = self
            .toks
            .get(self.at)
            .copied()
            .ok_or_else(|| self.err_here("expected more"))?;
        self.at += 1;
        Ok(t)
    }
    fn expect(&mut self, word: &str) -> Result<(), IoError> {
        if self.peek().is_some_and(|t| t.eq_ignore_ascii_case(word)) {
            self.at += 1;
            Ok(())
        } else {
            Err(self.err_here(&format!("expected {word:?}")))
        }
    }
    fn number(&mut self) -> Result<f64, IoError> {
        let (t, l) = self.next()?;
        let v: f64 = t
            .parse()
            .map_err(|_| self.err(l, format!("{t:?} is not a number")))?;
        if !v.is_finite() {
            return Err(self.err(l, format!("{t:?} is not a finite number")));
        }
        Ok(v)
    }
    fn offset(&mut self) -> Result<[f32; 3], IoError> {
        self.expect("OFFSET")?;
        Ok([
            self.number()? as f32,
            self.number()? as f32,
            self.number()? as f32,
        ])
    }
    /// Parses a joint block after its ROOT/JOINT keyword: name { OFFSET CHANNELS children }.
    fn joint(&mut self, bvh: &mut Bvh, parent: Option<usize>) -> Result<(), IoError> {
        let (name, line) = self.next()?;
        if name == "{" {
            return Err(self.err(line, "joint has no name"));
        }
        if bvh.names.len() >= MAX_JOINTS {
            return Err(self.err(line, format!("more than {MAX_JOINTS} joints")));
        }
        if bvh.names.iter().any(|n| n == name) {
            return Err(self.err(line, format!("joint name {name:?} is used twice")));
        }
        self.expect("{")?;
        let offset = self.offset()?;
        self.expect("CHANNELS")?;
        let (tok, cl) = self.next()?;
        let n: usize = tok
            .parse()
            .ok()
            .filter(|&n| n <= 6)
            .ok_or_else(|| self.err(cl, format!("CHANNELS count {tok:?} is not 0..6")))?;
        let mut channels = Vec::with_capacity(n);
        for i in 0..n {
            let (t, l) = self.next()?;
            let ch = Channel::parse(t).ok_or_else(|| {
                self.err(
                    l,
                    format!("CHANNELS declares {n} but entry {} is {t:?}, not a channel name (Xposition..Zrotation)", i + 1),
                )
            })?;
            if channels.contains(&ch) {
                return Err(self.err(l, format!("channel {t} is listed twice")));
            }
            channels.push(ch);
        }
        let me = bvh.names.len();
        bvh.names.push(name.to_string());
        bvh.parents.push(parent);
        bvh.offsets.push(offset);
        bvh.channels.push(channels);
        loop {
            let (t, l) = self.next()?;
            match t {
                "}" => return Ok(()),
                "JOINT" => self.joint(bvh, Some(me))?,
                "End" => {
                    self.expect("Site")?;
                    self.expect("{")?;
                    let o = self.offset()?;
                    self.expect("}")?;
                    bvh.end_sites.push((me, o));
                }
                "CHANNELS" => {
                    return Err(self.err(
                        l,
                        format!(
                            "second CHANNELS in joint {name:?}: the first one's count is wrong"
                        ),
                    ))
                }
                _ => {
                    return Err(self.err(
                        l,
                        format!("expected JOINT, End Site or }} in joint {name:?}, found {t:?}"),
                    ))
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHAIN: &str = "HIERARCHY
ROOT base
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT mid
  {
    OFFSET 0 1 0
    CHANNELS 2 Xrotation Zrotation
    JOINT tip
    {
      OFFSET 0 1 0
      CHANNELS 0
      End Site
      {
        OFFSET 0 0.5 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0
0 0 0 0 0 0 90 90
";

    fn near(a: [f32; 3], b: [f32; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn small_chain_known_answers() {
        let b = parse(CHAIN, Path::new("chain.bvh")).unwrap();
        assert_eq!(b.names, ["base", "mid", "tip"]);
        assert_eq!(b.parents, [None, Some(0), Some(1)]);
        assert_eq!((b.frames, b.channel_count(), b.duration()), (3, 8, 1.0));
        assert_eq!(b.end_sites, [(2, [0.0, 0.5, 0.0])]);
        assert_eq!(
            b.rest_positions(),
            [[0.0; 3], [0.0, 1.0, 0.0], [0.0, 2.0, 0.0]]
        );
        assert_eq!(b.world_positions(0), b.rest_positions());
        // Frame 1: root moved by (1,2,3) and turned 90 degrees about Z: +Y goes to -X.
        let w = b.world_positions(1);
        assert!(
            near(w[0], [1.0, 2.0, 3.0]) && near(w[2], [-1.0, 2.0, 3.0]),
            "{w:?}"
        );
        let pose = b.pose(1);
        assert_eq!(pose.root_translation, glam::Vec3::new(1.0, 2.0, 3.0));
        let q = pose.rotations[0];
        assert!((q.length() - 1.0).abs() < 1e-6);
        // Frame 2: mid has Xrotation 90 then Zrotation 90: R = Rx * Rz, so +Y -> -X -> -X.
        let w = b.world_positions(2);
        assert!(near(w[2], [-1.0, 1.0, 0.0]), "{w:?}");
    }

    #[test]
    fn channel_order_matters() {
        let swapped = CHAIN.replace(
            "CHANNELS 2 Xrotation Zrotation",
            "CHANNELS 2 Zrotation Xrotation",
        );
        let b = parse(&swapped, Path::new("swap.bvh")).unwrap();
        // R = Rz * Rx: +Y -> +Z -> +Z.
        assert!(near(b.world_positions(2)[2], [0.0, 1.0, 1.0]));
        let a = b.to_animation();
        assert_eq!(a.times, [0.0, 0.5, 1.0]);
        a.validate().unwrap();
        assert!(a.slides.is_empty(), "only the root has position channels");
    }

    #[test]
    fn position_channels_below_the_root_become_slides() {
        // mid telescopes along x (and turns), tip follows it.
        let slid = CHAIN
            .replace(
                "CHANNELS 2 Xrotation Zrotation",
                "CHANNELS 3 Xposition Xrotation Zrotation",
            )
            .replace("0 0 0 0 0 0 0 0\n", "0 0 0 0 0 0 0 0 0\n")
            .replace("1 2 3 90 0 0 0 0\n", "1 2 3 90 0 0 0.5 0 0\n")
            .replace("0 0 0 0 0 0 90 90\n", "0 0 0 0 0 0 -0.25 90 90\n");
        let b = parse(&slid, Path::new("slid.bvh")).unwrap();
        let a = b.to_animation();
        a.validate().unwrap();
        assert_eq!(a.sliding(), vec![false, true, false]);
        assert_eq!(
            (a.slide(1, 1), a.slide(2, 1)),
            ([0.5, 0.0, 0.0], [-0.25, 0.0, 0.0])
        );
        // The animation's own forward kinematics (joints turn about their rest position,
        // then slide in the parent's frame) puts every joint where the BVH does.
        let rest = b.rest_positions();
        for t in 0..3 {
            let mut g: Vec<glam::Affine3A> = Vec::new();
            for j in 0..b.len() {
                let c = glam::Vec3::from(rest[j]);
                let q = glam::Quat::from_array(a.frame(t)[j]);
                let local = glam::Affine3A::from_translation(c + glam::Vec3::from(a.slide(t, j)))
                    * glam::Affine3A::from_quat(q)
                    * glam::Affine3A::from_translation(-c);
                g.push(match b.parents[j] {
                    Some(p) => g[p] * local,
                    None => glam::Affine3A::from_translation(a.root_translation[t].into()) * local,
                });
            }
            for (j, w) in b.world_positions(t).iter().enumerate() {
                let ours: [f32; 3] = g[j].transform_point3(rest[j].into()).into();
                assert!(near(ours, *w), "frame {t} joint {j}: {ours:?} vs {w:?}");
            }
        }
    }

    fn err(text: &str) -> String {
        parse(text, Path::new("bad.bvh")).unwrap_err().to_string()
    }

    #[test]
    fn bad_input_names_the_line() {
        let e = err(&CHAIN[..CHAIN.len() - 10]);
        assert!(e.contains("bad.bvh") && e.contains("truncated"), "{e}");
        let e = err(&CHAIN[..200]);
        assert!(e.contains("line ") && e.contains("truncated"), "{e}");
        let e = err(&CHAIN.replace("CHANNELS 2 Xrotation", "CHANNELS 3 Xrotation"));
        assert!(
            e.contains("line 10") && e.contains("CHANNELS declares 3"),
            "{e}"
        );
        let e = err(&CHAIN.replace(
            "CHANNELS 2 Xrotation Zrotation",
            "CHANNELS 1 Xrotation Zrotation",
        ));
        assert!(e.contains("line 9"), "{e}");
        let e = err(&CHAIN.replace("1 2 3 90", "1 2 x 90"));
        assert!(
            e.contains("line 25") && e.contains("\"x\" is not a number"),
            "{e}"
        );
        let e = err(&CHAIN.replace("Frames: 3", "Frames: 99999999999"));
        assert!(e.contains("line 22") && e.contains("accepted"), "{e}");
        let e = err(&CHAIN.replace("Frames: 3", "Frames: 9000000"));
        assert!(e.contains("truncated"), "{e}");
        let e = err(&CHAIN.replace("Frames: 3", "Frames: 2"));
        assert!(
            e.contains("line 26") && e.contains("past the last frame"),
            "{e}"
        );
        for t in ["nan", "1e-50", "1e300"] {
            let e = err(&CHAIN.replace("Frame Time: 0.5", &format!("Frame Time: {t}")));
            let named = e.contains("Frame Time") || e.contains("not a finite number");
            assert!(e.contains("line 23") && named, "{t}: {e}");
        }
        let e = err(&CHAIN.replace(
            "OFFSET 0 1 0\n    CHANNELS 2",
            "OFFSET 0 inf 0\n    CHANNELS 2",
        ));
        assert!(e.contains("line 8") && e.contains("finite"), "{e}");
        let e = err("HIERARCHY\nMOTION\n");
        assert!(e.contains("expected ROOT"), "{e}");
        let e = err("");
        assert!(e.contains("HIERARCHY"), "{e}");
        let bare = parse(
            &CHAIN
                .replace("Frames: 3", "Frames: 0")
                .replace("0 0 0 0 0 0 0 0\n1 2 3 90 0 0 0 0\n0 0 0 0 0 0 90 90\n", ""),
            Path::new("bare.bvh"),
        )
        .unwrap();
        assert_eq!(bare.world_positions(0), bare.rest_positions());
        let e = err(&CHAIN.replace("JOINT tip", "JOINT mid"));
        assert!(e.contains("used twice"), "{e}");
    }

    #[test]
    fn shared_walk_clip() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/bvh/walk.bvh");
        if !p.exists() {
            eprintln!("skipping: {} is absent", p.display());
            return;
        }
        let b = read(&p).unwrap();
        assert_eq!((b.len(), b.frames), (31, 344));
        assert!((1.0 / b.frame_time - 120.0).abs() < 0.01);
        let rest = b.rest_positions();
        // Forward kinematics keeps every bone's length in every frame.
        for t in [0, 100, 343] {
            let w = b.world_positions(t);
            for j in 1..b.len() {
                let p = b.parents[j].unwrap();
                let d = |x: &[[f32; 3]]| (glam::Vec3::from(x[j]) - glam::Vec3::from(x[p])).length();
                assert!((d(&w) - d(&rest)).abs() < 1e-3 * (1.0 + d(&rest)));
            }
        }
        b.to_animation().validate().unwrap();
    }
}
