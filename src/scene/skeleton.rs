use super::SceneError;

/// A joint hierarchy in its rest pose: world-space joint positions, parents listed
/// before their children (root parent = None), names.
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    /// Joint names, unique.
    pub names: Vec<String>,
    /// Parent of each joint; None for roots. Every parent index is smaller than its child's.
    pub parents: Vec<Option<usize>>,
    /// Rest-pose world positions of the joints.
    pub rest: Vec<[f32; 3]>,
}

impl Skeleton {
    /// Number of joints.
    pub fn len(&self) -> usize {
        self.parents.len()
    }
    /// True when there are no joints.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }
    /// Children lists per joint.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.len()];
        for (j, p) in self.parents.iter().enumerate() {
            if let Some(p) = p {
                c[*p].push(j);
            }
        }
        c
    }
    /// Depth of the deepest joint (a root alone has depth 0).
    pub fn max_depth(&self) -> usize {
        let mut d = vec![0usize; self.len()];
        for j in 0..self.len() {
            if let Some(p) = self.parents[j] {
                d[j] = d[p] + 1;
            }
        }
        d.into_iter().max().unwrap_or(0)
    }
    /// Checks sizes, parent order (which also rules out cycles) and finiteness.
    pub fn validate(&self) -> Result<(), SceneError> {
        let n = self.len();
        if self.names.len() != n || self.rest.len() != n {
            return Err(SceneError::Invalid(format!(
                "skeleton arrays disagree: {n} parents, {} names, {} rest positions",
                self.names.len(),
                self.rest.len()
            )));
        }
        for (j, p) in self.parents.iter().enumerate() {
            if let Some(p) = *p {
                if p >= j {
                    return Err(SceneError::Invalid(format!(
                        "joint {j} has parent {p}, which does not come before it"
                    )));
                }
            }
        }
        if self.rest.iter().flatten().any(|v| !v.is_finite()) {
            return Err(SceneError::Invalid(
                "skeleton rest positions contain NaN or infinite values".into(),
            ));
        }
        Ok(())
    }
}
