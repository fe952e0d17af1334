//! Rigging from motion: skeleton candidates, tree construction (FPS, Prim, prune and
//! merge, Alg. 2 simplification, symmetry), skinning weights and pose fitting.

mod model;

pub use model::Rig;
