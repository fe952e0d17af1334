//! Skeleton construction from candidate nodes with trajectories (RigGS supplementary Alg. 1
//! and 2): farthest-point sampling, Prim's MST on time-averaged distances, root choice,
//! prune and merge with `r`, recursive path simplification with the Eq. 1 score summed over
//! time and the `l_bar` threshold, at most `eps3` edges per path, then symmetry enhancement
//! when part labels exist.

use super::candidates::farthest_point_sample;
use super::math::{segment_distance, v};
use crate::scene::Sequence;
use glam::DVec3;
use rayon::prelude::*;
use std::collections::VecDeque;

/// Node trajectories: `pos[i * frames + f]` is node i at frame f.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracks {
    /// Frames per node.
    pub frames: usize,
    /// Positions, node-major.
    pub pos: Vec<DVec3>,
}

impl Tracks {
    /// Builds from one trajectory per node.
    pub fn from_nested(per: Vec<Vec<DVec3>>, frames: usize) -> Self {
        Tracks {
            frames,
            pos: per.into_iter().flatten().collect(),
        }
    }
    /// Tracks of the elements of a sequence.
    pub fn from_sequence(seq: &Sequence) -> Self {
        let (n, t) = (seq.n, seq.frames());
        let mut pos = vec![DVec3::ZERO; n * t];
        for f in 0..t {
            for i in 0..n {
                pos[i * t + f] = v(seq.positions[f * n + i]);
            }
        }
        Tracks { frames: t, pos }
    }
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.pos.len().checked_div(self.frames).unwrap_or(0)
    }
    /// True when there are no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The trajectory of node i.
    pub fn track(&self, i: usize) -> &[DVec3] {
        &self.pos[i * self.frames..(i + 1) * self.frames]
    }
    /// Node i at frame f.
    pub fn at(&self, i: usize, f: usize) -> DVec3 {
        self.pos[i * self.frames + f]
    }
    /// The selected nodes, in order.
    pub fn select(&self, idx: &[usize]) -> Tracks {
        Tracks {
            frames: self.frames,
            pos: idx.iter().flat_map(|&i| self.track(i).to_vec()).collect(),
        }
    }
}

/// Template (rest) frame: among the 5 frames closest to the time-averaged positions, the
/// one whose points spread most (sum of squared distances to their centroid). RigGS uses
/// the largest silhouette area; the spread is its stand-in when there are no images.
pub fn template_frame(seq: &Sequence) -> usize {
    let (n, t) = (seq.n, seq.frames());
    if t <= 1 || n == 0 {
        return 0;
    }
    let mut mean = vec![DVec3::ZERO; n];
    for f in 0..t {
        for (m, p) in mean.iter_mut().zip(seq.frame(f)) {
            *m += v(*p) / t as f64;
        }
    }
    let mut dist: Vec<(f64, usize)> = (0..t)
        .into_par_iter()
        .map(|f| {
            let d = seq
                .frame(f)
                .iter()
                .zip(&mean)
                .map(|(p, m)| (v(*p) - *m).length_squared())
                .sum::<f64>();
            (d, f)
        })
        .collect();
    dist.sort_by(|a, b| a.0.total_cmp(&b.0));
    let spread = |f: usize| {
        let pts: Vec<DVec3> = seq.frame(f).iter().map(|p| v(*p)).collect();
        let c = pts.iter().copied().sum::<DVec3>() / n as f64;
        pts.iter().map(|p| (*p - c).length_squared()).sum::<f64>()
    };
    dist.iter()
        .take(5)
        .map(|&(_, f)| (spread(f), f))
        .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)))
        .map(|(_, f)| f)
        .unwrap_or(0)
}

/// Options of skeleton construction (defaults are the paper's).
#[derive(Clone, Debug, PartialEq)]
pub struct SkeletonOptions {
    /// Farthest-point sample size of the dense tree.
    pub samples: usize,
    /// Prune/merge threshold r (nodes).
    pub r: usize,
    /// Most edges per path between key points (eps3).
    pub eps3: usize,
    /// Symmetry: path length tolerance (eps1).
    pub eps1: f64,
    /// Symmetry: label overlap (eps2).
    pub eps2: f64,
}

impl Default for SkeletonOptions {
    fn default() -> Self {
        SkeletonOptions {
            samples: 200,
            r: 3,
            eps3: 3,
            eps1: 0.3,
            eps2: 0.6,
        }
    }
}

/// A skeleton whose joints carry trajectories; `parents[0] == None`, parents first.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackSkeleton {
    /// Parent of each joint.
    pub parents: Vec<Option<usize>>,
    /// Joint trajectories.
    pub joints: Tracks,
}

/// Mean over frames of the distance between nodes a and b.
fn avg_dist(t: &Tracks, a: usize, b: usize) -> f64 {
    let f = t.frames.max(1) as f64;
    t.track(a)
        .iter()
        .zip(t.track(b))
        .map(|(x, y)| (*x - *y).length())
        .sum::<f64>()
        / f
}

/// Prim's minimum spanning tree on time-averaged distances: adjacency lists.
pub fn prim_mst(t: &Tracks) -> Vec<Vec<usize>> {
    let n = t.len();
    let mut adj = vec![Vec::new(); n];
    if n == 0 {
        return adj;
    }
    let mut in_tree = vec![false; n];
    let mut best = vec![f64::INFINITY; n];
    let mut from = vec![usize::MAX; n];
    best[0] = 0.0;
    for _ in 0..n {
        let u = (0..n)
            .filter(|&i| !in_tree[i])
            .min_by(|&a, &b| best[a].total_cmp(&best[b]));
        let Some(u) = u else { break };
        in_tree[u] = true;
        if from[u] != usize::MAX {
            adj[u].push(from[u]);
            adj[from[u]].push(u);
        }
        let d: Vec<(usize, f64)> = (0..n)
            .into_par_iter()
            .filter(|&i| !in_tree[i])
            .map(|i| (i, avg_dist(t, u, i)))
            .collect();
        for (i, di) in d {
            if di < best[i] {
                best[i] = di;
                from[i] = u;
            }
        }
    }
    adj
}

/// A mutable tree over nodes with removable members and mergeable trajectories.
struct Tree {
    adj: Vec<Vec<usize>>,
    alive: Vec<bool>,
    tracks: Vec<Vec<DVec3>>,
}

impl Tree {
    fn degree(&self, i: usize) -> usize {
        self.adj[i].len()
    }
    fn remove(&mut self, i: usize) {
        let nb = std::mem::take(&mut self.adj[i]);
        for j in nb {
            self.adj[j].retain(|&x| x != i);
        }
        self.alive[i] = false;
    }
    /// Walks from `from` through `next` along degree-2 nodes; returns the passing nodes and
    /// the first node of degree != 2.
    fn walk(&self, from: usize, next: usize) -> (Vec<usize>, usize) {
        let (mut prev, mut cur) = (from, next);
        let mut passing = Vec::new();
        while self.degree(cur) == 2 {
            passing.push(cur);
            let nx = if self.adj[cur][0] == prev {
                self.adj[cur][1]
            } else {
                self.adj[cur][0]
            };
            prev = cur;
            cur = nx;
            if cur == from {
                break;
            }
        }
        (passing, cur)
    }
}

/// Prunes short leaf branches and merges close junctions (r nodes), as Alg. 1 line 4.
fn prune_and_merge(tree: &mut Tree, r: usize) {
    let n = tree.adj.len();
    // Leaf branches reaching a junction in fewer than r passing nodes go.
    let leaves: Vec<usize> = (0..n)
        .filter(|&i| tree.alive[i] && tree.degree(i) == 1)
        .collect();
    for l in leaves {
        if !tree.alive[l] || tree.degree(l) != 1 {
            continue;
        }
        let (passing, end) = tree.walk(l, tree.adj[l][0]);
        if tree.degree(end) >= 3 && passing.len() < r {
            for p in passing {
                tree.remove(p);
            }
            tree.remove(l);
        }
    }
    // Junction pairs joined by fewer than r passing nodes merge into one node.
    loop {
        let mut merged = false;
        'outer: for a in 0..n {
            if !tree.alive[a] || tree.degree(a) < 3 {
                continue;
            }
            for &nb in tree.adj[a].clone().iter() {
                let (passing, b) = tree.walk(a, nb);
                if b != a && tree.degree(b) >= 3 && passing.len() < r {
                    for p in passing {
                        tree.remove(p);
                    }
                    // Average the trajectories and hand b's neighbours to a.
                    let tb = tree.tracks[b].clone();
                    for (x, y) in tree.tracks[a].iter_mut().zip(tb) {
                        *x = (*x + y) * 0.5;
                    }
                    let nbs: Vec<usize> = tree.adj[b].clone();
                    tree.remove(b);
                    for c in nbs {
                        if c != a && !tree.adj[a].contains(&c) {
                            tree.adj[a].push(c);
                            tree.adj[c].push(a);
                        }
                    }
                    merged = true;
                    break 'outer;
                }
            }
        }
        if !merged {
            break;
        }
    }
}

/// Root: the junction that reaches most nodes by BFS before meeting the first leaf (any node
/// when the tree has no junction, so a chain roots near its middle).
fn choose_root(tree: &Tree) -> usize {
    let n = tree.adj.len();
    let alive: Vec<usize> = (0..n).filter(|&i| tree.alive[i]).collect();
    let junctions: Vec<usize> = alive
        .iter()
        .copied()
        .filter(|&i| tree.degree(i) >= 3)
        .collect();
    let pool = if junctions.is_empty() {
        &alive
    } else {
        &junctions
    };
    let reach = |s: usize| {
        if tree.degree(s) <= 1 {
            return 0;
        }
        let mut seen = vec![false; n];
        let mut q = VecDeque::from([s]);
        seen[s] = true;
        let mut count = 0;
        while let Some(u) = q.pop_front() {
            if tree.degree(u) <= 1 {
                break;
            }
            count += 1;
            for &w in &tree.adj[u] {
                if !seen[w] {
                    seen[w] = true;
                    q.push_back(w);
                }
            }
        }
        count
    };
    pool.iter()
        .copied()
        .max_by_key(|&s| (reach(s), std::cmp::Reverse(s)))
        .unwrap_or(0)
}

/// Per-path selection of interior joints (Alg. 2) with the Eq. 1 score averaged over time;
/// a split is kept while the time-averaged distance of the chosen point to the segment is
/// at least `l_bar`, and a path gets at most `eps3` edges. Returns path positions (indices
/// into `path`), sorted.
fn simplify_path(path: &[&[DVec3]], l_bar: f64, eps3: usize) -> Vec<usize> {
    let frames = path.first().map_or(0, |p| p.len()).max(1) as f64;
    let mut cuts: Vec<usize> = vec![0, path.len() - 1];
    while cuts.len() - 1 < eps3.max(1) {
        // The best candidate over all current sub-paths (the recursion of Alg. 2, visited
        // best-first so that the eps3 cap keeps the strongest turning points).
        let mut best: Option<(f64, usize)> = None;
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            for i in a + 1..b {
                let (mut s, mut dl) = (0.0, 0.0);
                for f in 0..path[i].len() {
                    let (p, ja, jb) = (path[i][f], path[a][f], path[b][f]);
                    let d = segment_distance(p, ja, jb);
                    s += d - 0.1 * (p - ja).length().min((p - jb).length());
                    dl += d;
                }
                let (s, dl) = (s / frames, dl / frames);
                if dl >= l_bar && best.is_none_or(|(bs, _)| s > bs) {
                    best = Some((s, i));
                }
            }
        }
        match best {
            Some((_, i)) => {
                cuts.push(i);
                cuts.sort_unstable();
            }
            None => break,
        }
    }
    cuts
}

/// Part labels of candidate nodes for symmetry enhancement.
pub type Labels<'a> = Option<&'a [u32]>;

/// Builds the sparse skeleton from candidate nodes (RigGS Alg. 1). `labels` (one per node)
/// enable symmetry enhancement.
pub fn build(
    nodes: &Tracks,
    template: usize,
    labels: Labels,
    o: &SkeletonOptions,
) -> TrackSkeleton {
    let f = template.min(nodes.frames.saturating_sub(1));
    let rest: Vec<DVec3> = (0..nodes.len()).map(|i| nodes.at(i, f)).collect();
    let pick = farthest_point_sample(&rest, o.samples);
    let sampled = nodes.select(&pick);
    let sampled_labels: Option<Vec<u32>> = labels.map(|l| pick.iter().map(|&i| l[i]).collect());
    let n = sampled.len();
    if n <= 1 {
        return TrackSkeleton {
            parents: vec![None; n],
            joints: sampled,
        };
    }
    let adj = prim_mst(&sampled);
    let mut tree = Tree {
        adj,
        alive: vec![true; n],
        tracks: (0..n).map(|i| sampled.track(i).to_vec()).collect(),
    };
    prune_and_merge(&mut tree, o.r);
    let root = choose_root(&tree);
    // l_bar: mean time-averaged edge length of the pruned tree.
    let frames = nodes.frames.max(1) as f64;
    let mut edges = 0usize;
    let mut total = 0.0;
    for a in 0..n {
        for &b in &tree.adj[a] {
            if a < b {
                edges += 1;
                total += tree.tracks[a]
                    .iter()
                    .zip(&tree.tracks[b])
                    .map(|(x, y)| (*x - *y).length())
                    .sum::<f64>()
                    / frames;
            }
        }
    }
    let l_bar = if edges > 0 { total / edges as f64 } else { 0.0 };
    // Paths between key points, oriented away from the root.
    let is_key = |i: usize| i == root || tree.degree(i) != 2;
    let mut paths: Vec<(usize, Vec<usize>)> = Vec::new(); // (parent path index or MAX, nodes)
    let mut stack = vec![(root, usize::MAX, usize::MAX)];
    let mut visited = vec![false; n];
    visited[root] = true;
    while let Some((k, from, parent_path)) = stack.pop() {
        for &nb in &tree.adj[k] {
            if nb == from || visited[nb] {
                continue;
            }
            let mut nodes_on = vec![k, nb];
            visited[nb] = true;
            let (mut prev, mut cur) = (k, nb);
            while !is_key(cur) {
                let nx = *tree.adj[cur].iter().find(|&&x| x != prev).unwrap_or(&cur);
                if nx == cur || visited[nx] {
                    break;
                }
                visited[nx] = true;
                nodes_on.push(nx);
                prev = cur;
                cur = nx;
            }
            paths.push((parent_path, nodes_on));
            stack.push((cur, prev, paths.len() - 1));
        }
    }
    let mut cuts: Vec<Vec<usize>> = paths
        .iter()
        .map(|(_, p)| {
            let tr: Vec<&[DVec3]> = p.iter().map(|&i| tree.tracks[i].as_slice()).collect();
            simplify_path(&tr, l_bar, o.eps3)
        })
        .collect();
    if let Some(lab) = &sampled_labels {
        symmetrize(&paths, &mut cuts, &tree.tracks, lab, o);
    }
    // Emit joints: root first, then each path's cut nodes in path order.
    let mut parents = vec![None];
    let mut out_tracks = vec![tree.tracks[root].clone()];
    let mut end_joint = vec![0usize; paths.len()];
    let mut start_joint = vec![0usize; paths.len()];
    // Paths were pushed in DFS discovery order, so a path's parent path comes first.
    for (pi, (pp, p)) in paths.iter().enumerate() {
        let start = if *pp == usize::MAX { 0 } else { end_joint[*pp] };
        start_joint[pi] = start;
        let mut last = start;
        for &c in cuts[pi].iter().skip(1) {
            parents.push(Some(last));
            out_tracks.push(tree.tracks[p[c]].clone());
            last = parents.len() - 1;
        }
        end_joint[pi] = last;
    }
    TrackSkeleton {
        parents,
        joints: Tracks::from_nested(out_tracks, nodes.frames),
    }
}

/// Symmetry enhancement: paths of similar length (eps1) and overlapping labels (eps2) get
/// the cut pattern of the one whose edge count is closest to eps3, placed at the same
/// relative arc lengths.
fn symmetrize(
    paths: &[(usize, Vec<usize>)],
    cuts: &mut [Vec<usize>],
    tracks: &[Vec<DVec3>],
    labels: &[u32],
    o: &SkeletonOptions,
) {
    let arc = |p: &[usize]| -> Vec<f64> {
        let mut a = vec![0.0];
        for w in p.windows(2) {
            let d = tracks[w[0]]
                .iter()
                .zip(&tracks[w[1]])
                .map(|(x, y)| (*x - *y).length())
                .sum::<f64>()
                / tracks[w[0]].len().max(1) as f64;
            a.push(a.last().copied().unwrap_or(0.0) + d);
        }
        a
    };
    let arcs: Vec<Vec<f64>> = paths.iter().map(|(_, p)| arc(p)).collect();
    let sem = |p: &[usize]| -> Vec<u32> {
        let mut s: Vec<u32> = p.iter().map(|&i| labels[i]).collect();
        s.sort_unstable();
        s.dedup();
        s
    };
    for a in 0..paths.len() {
        for b in a + 1..paths.len() {
            let (la, lb) = (
                arcs[a].last().copied().unwrap_or(0.0),
                arcs[b].last().copied().unwrap_or(0.0),
            );
            if (la - lb).abs() >= o.eps1 * la.max(lb) || la <= 0.0 || lb <= 0.0 {
                continue;
            }
            let (sa, sb) = (sem(&paths[a].1), sem(&paths[b].1));
            let inter = sa.iter().filter(|x| sb.contains(x)).count();
            let union = sa.len() + sb.len() - inter;
            if inter as f64 <= o.eps2 * union as f64 {
                continue;
            }
            let moderate = |c: &Vec<usize>| (c.len() as i64 - 1 - o.eps3 as i64).abs();
            let (tpl, other) = if moderate(&cuts[a]) <= moderate(&cuts[b]) {
                (a, b)
            } else {
                (b, a)
            };
            let (lt, lo) = (
                arcs[tpl].last().copied().unwrap_or(1.0),
                arcs[other].last().copied().unwrap_or(1.0),
            );
            let m = paths[other].1.len();
            let mut new_cuts: Vec<usize> = cuts[tpl]
                .iter()
                .map(|&c| {
                    let rel = arcs[tpl][c] / lt;
                    (0..m)
                        .min_by(|&i, &j| {
                            (arcs[other][i] / lo - rel)
                                .abs()
                                .total_cmp(&(arcs[other][j] / lo - rel).abs())
                        })
                        .unwrap_or(0)
                })
                .collect();
            new_cuts[0] = 0;
            if let Some(l) = new_cuts.last_mut() {
                *l = m - 1;
            }
            new_cuts.sort_unstable();
            new_cuts.dedup();
            cuts[other] = new_cuts;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nodes along a "T": a bar along x from -1 to 1 and a stem down to y = -2, static.
    fn t_shape() -> Tracks {
        let mut per = Vec::new();
        for i in 0..=40 {
            per.push(vec![DVec3::new(-1.0 + i as f64 * 0.05, 0.0, 0.0)]);
        }
        for i in 1..=40 {
            per.push(vec![DVec3::new(0.0, -(i as f64) * 0.05, 0.0)]);
        }
        // A one-node spur off the stem: pruned with r = 3.
        per.push(vec![DVec3::new(0.04, -1.0, 0.0)]);
        Tracks::from_nested(per, 1)
    }

    #[test]
    fn t_shape_gives_three_branches_from_the_junction() {
        let s = build(&t_shape(), 0, None, &SkeletonOptions::default());
        let root = s.joints.at(0, 0);
        assert!(root.length() < 0.06, "root at {root}");
        let children = s.parents.iter().filter(|p| **p == Some(0)).count();
        assert_eq!(children, 3, "parents {:?}", s.parents);
        for (j, p) in s.parents.iter().enumerate().skip(1) {
            assert!(p.is_some_and(|p| p < j));
        }
    }

    #[test]
    fn bent_path_is_split_at_the_turn_over_time() {
        // A chain that is straight at frame 0 and bent 90 degrees at its middle at frame 1.
        let mut per = Vec::new();
        for i in 0..=40 {
            let s = i as f64 * 0.05;
            let bent = if s <= 1.0 {
                DVec3::new(s, 0.0, 0.0)
            } else {
                DVec3::new(1.0, s - 1.0, 0.0)
            };
            per.push(vec![DVec3::new(s, 0.0, 0.0), bent]);
        }
        let s = build(
            &Tracks::from_nested(per, 2),
            0,
            None,
            &SkeletonOptions::default(),
        );
        let elbow = (0..s.joints.len())
            .any(|j| (s.joints.at(j, 1) - DVec3::new(1.0, 0.0, 0.0)).length() < 0.11);
        assert!(elbow, "no joint near the elbow: {:?}", s.joints.pos);
        assert!(s.parents.len() <= 4);
    }

    #[test]
    fn symmetric_paths_get_the_same_joint_count() {
        // Two arms from a junction, one wiggly (3 edges) one straight-ish; same labels.
        let mut per = vec![vec![DVec3::ZERO]];
        let mut labels = vec![0u32];
        for side in [-1.0, 1.0] {
            for i in 1..=30 {
                let x = i as f64 * 0.05;
                let y = if side > 0.0 {
                    0.3 * (x * 3.0).sin()
                } else {
                    0.0
                };
                per.push(vec![DVec3::new(side * x, y, 0.0)]);
                labels.push(1);
            }
        }
        for i in 1..=30 {
            per.push(vec![DVec3::new(0.0, -(i as f64) * 0.05, 0.0)]);
            labels.push(2);
        }
        let tr = Tracks::from_nested(per, 1);
        let o = SkeletonOptions::default();
        let s = build(&tr, 0, Some(&labels), &o);
        let left = (0..s.joints.len())
            .filter(|&j| s.joints.at(j, 0).x < -0.01)
            .count();
        let right = (0..s.joints.len())
            .filter(|&j| s.joints.at(j, 0).x > 0.01)
            .count();
        assert_eq!(left, right, "{:?}", s.joints.pos);
    }

    #[test]
    fn template_is_an_average_like_frame() {
        let times = vec![0.0, 1.0, 2.0];
        let f0 = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let f1 = vec![[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]];
        let f2 = vec![[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]];
        let s = Sequence::from_frames(times, vec![f0, f1, f2], vec![]).unwrap();
        // Fewer than 5 frames: all are candidates; the widest spread wins.
        assert_eq!(template_frame(&s), 2);
    }
}
