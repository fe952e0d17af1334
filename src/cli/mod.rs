//! Subcommands. Each file holds one subcommand's arguments and its `run`.

mod bench;
mod demo;
mod eval;
mod export;
mod info;
mod prepare;
pub mod progress;
mod reconstruct;
mod render;
mod rig;
mod run;
mod sample;
mod synth;

use clap::{Parser, Subcommand};

/// Turns a video of an articulated object into a rigged, animated 3D asset (glTF + USD).
#[derive(Parser)]
#[command(name = "riggs", version, about, long_about = None)]
pub struct Cli {
    /// Hide progress bars.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// The main job on a built-in example: synthetic creature -> rig -> GLB + USD + pictures.
    Demo(demo::Args),
    /// Benchmarks (print a table of timings and sizes).
    Bench(bench::Args),
    /// Write a rig or a skinned glTF as GLB and USD (checked, reduced, with the error it costs).
    Export(export::Args),
    /// Print a rig's metrics, compared with ground truth when given.
    Eval(eval::Args),
    /// Reconstruct dynamic Gaussians driven by control nodes from a D-NeRF video (RigGS stage 1).
    Reconstruct(reconstruct::Args),
    /// Print what an input holds: frames, cameras, elements, joints, clip length.
    Info(info::Args),
    /// A video of a real capture into a dataset: frames (ffmpeg), masks, cameras (COLMAP).
    Prepare(prepare::Args),
    /// The whole product on a D-NeRF video: reconstruct -> rig -> export GLB + USD + metrics.
    Run(run::Args),
    /// Fit a skeleton, skinning weights and per-frame poses to any deforming capture.
    Rig(rig::Args),
    /// Sample a skinned, animated glTF into a ground-truth sequence.
    Sample(sample::Args),
    /// Render a Gaussian PLY to PNG from an orbit camera (or a turntable of views).
    Render(render::Args),
    /// Render a synthetic creature as a D-NeRF dataset with ground truth (skeleton, weights, motion).
    Synth(synth::Args),
}

/// Runs one subcommand, reporting progress through `ui`.
pub fn run(c: Command, ui: &progress::Ui) -> anyhow::Result<()> {
    match c {
        Command::Demo(a) => demo::run(a, ui),
        Command::Bench(a) => bench::run(a, ui),
        Command::Export(a) => export::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Info(a) => info::run(a),
        Command::Prepare(a) => prepare::run(a, ui),
        Command::Reconstruct(a) => reconstruct::run(a, ui),
        Command::Rig(a) => rig::run(a),
        Command::Run(a) => run::run(a, ui),
        Command::Sample(a) => sample::run(a),
        Command::Render(a) => render::run(a),
        Command::Synth(a) => synth::run(a, ui),
    }
}

/// The rest skeleton of a skinned asset (joint world positions from the inverse binds).
pub fn skeleton_of(a: &riggs_exporters::SkinnedAsset) -> riggs::scene::Skeleton {
    riggs::scene::Skeleton {
        names: a.joints.iter().map(|j| j.name.clone()).collect(),
        parents: a.joints.iter().map(|j| j.parent).collect(),
        rest: a
            .rest_world()
            .iter()
            .map(|m| m.w_axis.truncate().as_vec3().to_array())
            .collect(),
    }
}
