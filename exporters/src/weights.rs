//! Influences as a file stores them: top-k per element, no duplicate joints, unused
//! slots (joint 0, weight 0), renormalised after quantising so the stored values sum to 1
//! as the glTF validator requires.

use crate::asset::Influences;

/// How WEIGHTS_n are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WeightFormat {
    /// float32; the stored sum is within 2e-7 x non-zero slots of 1.
    #[default]
    Float,
    /// normalised unsigned short; the stored sum is exactly 65535.
    U16,
    /// normalised unsigned byte; the stored sum is exactly 255.
    U8,
}

impl WeightFormat {
    /// The largest stored integer (1 for float).
    fn levels(self) -> u32 {
        match self {
            WeightFormat::Float => 1,
            WeightFormat::U16 => 65535,
            WeightFormat::U8 => 255,
        }
    }
}

/// Keeps the `max_k` largest influences of each element (duplicates merged), pads to a
/// multiple of 4 slots, and renormalises the weights as they will be stored in `format`.
/// The returned weights are the stored values (as f32), so skinning them gives the
/// deformation a reader of the file computes.
pub fn prepare(inf: &Influences, max_k: usize, format: WeightFormat) -> Influences {
    let n = inf.len();
    let kept = max_k.clamp(1, inf.k.max(1));
    // Stored at width `kept` first, then packed to the fewest sets of 4 that hold the
    // busiest element, so merged duplicates do not cost a JOINTS_1 set.
    let mut joints = vec![0u16; n * kept];
    let mut weights = vec![0.0f32; n * kept];
    let mut used = 1;
    let mut slots: Vec<(u16, f64)> = Vec::with_capacity(inf.k);
    for i in 0..n {
        slots.clear();
        for s in 0..inf.k {
            let (j, w) = (inf.joints[i * inf.k + s], inf.weights[i * inf.k + s] as f64);
            if w > 0.0 {
                match slots.iter_mut().find(|(sj, _)| *sj == j) {
                    Some(slot) => slot.1 += w,
                    None => slots.push((j, w)),
                }
            }
        }
        // Largest first; ties by joint so the output is deterministic.
        slots.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        slots.truncate(kept);
        if slots.is_empty() {
            // No influence at all: bind rigidly to the root (index 0) rather than vanish.
            slots.push((0, 1.0));
        }
        let sum: f64 = slots.iter().map(|s| s.1).sum();
        let rj = &mut joints[i * kept..(i + 1) * kept];
        let rw = &mut weights[i * kept..(i + 1) * kept];
        quantise(&slots, sum, format, rj, rw);
        used = used.max(rw.iter().filter(|w| **w > 0.0).count());
    }
    let k = used.div_ceil(4) * 4;
    let mut out = Influences {
        k,
        joints: vec![0; n * k],
        weights: vec![0.0; n * k],
    };
    let w = used.min(kept);
    for i in 0..n {
        out.joints[i * k..i * k + w].copy_from_slice(&joints[i * kept..i * kept + w]);
        out.weights[i * k..i * k + w].copy_from_slice(&weights[i * kept..i * kept + w]);
    }
    out
}

fn quantise(slots: &[(u16, f64)], sum: f64, format: WeightFormat, rj: &mut [u16], rw: &mut [f32]) {
    match format {
        WeightFormat::Float => {
            for (s, (j, w)) in slots.iter().enumerate() {
                rj[s] = *j;
                rw[s] = (w / sum) as f32;
            }
            // Put the f32 rounding residue on the largest slot so the stored sum is ~exact.
            let stored: f64 = rw.iter().map(|w| *w as f64).sum();
            rw[0] = (rw[0] as f64 + (1.0 - stored)) as f32;
        }
        WeightFormat::U16 | WeightFormat::U8 => {
            let levels = format.levels();
            let mut q: Vec<u32> = slots
                .iter()
                .map(|(_, w)| (w / sum * levels as f64).round() as u32)
                .collect();
            let total: i64 = q.iter().map(|v| *v as i64).sum();
            // Fix the rounding on the largest slot so the integers sum to `levels` exactly.
            q[0] = (q[0] as i64 + levels as i64 - total).max(0) as u32;
            let mut s_out = 0;
            for (s, (j, _)) in slots.iter().enumerate() {
                if q[s] > 0 {
                    rj[s_out] = *j;
                    rw[s_out] = q[s] as f32 / levels as f32;
                    s_out += 1;
                }
            }
        }
    }
}

/// The stored integer of a normalised weight (inverse of the division in `prepare`).
pub fn to_unorm(w: f32, format: WeightFormat) -> u32 {
    (w as f64 * format.levels() as f64).round() as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inf(k: usize, joints: Vec<u16>, weights: Vec<f32>) -> Influences {
        Influences { k, joints, weights }
    }

    #[test]
    fn top_k_merges_duplicates_and_pads_with_joint_zero() {
        let i = inf(5, vec![3, 7, 3, 2, 9], vec![0.2, 0.3, 0.2, 0.05, 0.25]);
        let p = prepare(&i, 2, WeightFormat::Float);
        assert_eq!(p.k, 4);
        assert_eq!(&p.joints, &[3, 7, 0, 0]);
        assert!((p.weights[0] - 0.4 / 0.7).abs() < 1e-6);
        assert_eq!(&p.weights[2..], &[0.0, 0.0]);
    }

    #[test]
    fn float_sums_are_within_validator_tolerance() {
        let w = [0.1f32, 0.2, 0.3, 0.15, 0.05, 0.1, 0.07, 0.03];
        let i = inf(8, (0..8).collect(), w.to_vec());
        let p = prepare(&i, 8, WeightFormat::Float);
        assert_eq!(p.k, 8);
        let s: f64 = p.weights.iter().map(|v| *v as f64).sum();
        assert!((s - 1.0).abs() <= 2e-7 * 8.0, "{s}");
        let mut seen: Vec<u16> = p
            .joints
            .iter()
            .zip(&p.weights)
            .filter(|(_, w)| **w > 0.0)
            .map(|(j, _)| *j)
            .collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 8);
    }

    #[test]
    fn unorm_sums_are_exact() {
        let i = inf(3, vec![0, 1, 2], vec![1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0]);
        for f in [WeightFormat::U8, WeightFormat::U16] {
            let p = prepare(&i, 4, f);
            let s: u32 = p.weights.iter().map(|w| to_unorm(*w, f)).sum();
            assert_eq!(s, f.levels());
        }
    }

    #[test]
    fn element_without_weight_binds_to_root() {
        let i = inf(2, vec![4, 5], vec![0.0, 0.0]);
        let p = prepare(&i, 4, WeightFormat::Float);
        assert_eq!((p.joints[0], p.weights[0]), (0, 1.0));
    }
}
