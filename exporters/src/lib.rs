//! The standard skinned asset (skeleton, inverse binds, weights, proxy mesh, splats,
//! clips) and the writers that turn it into glTF 2.0 (GLB) and USD.

pub mod asset;

pub use asset::{
    Channel, ChannelValues, Clip, Influences, Joint, MorphWeights, ProxyMesh, SkinnedAsset, Splats,
    Trs,
};
