//! Subcommands. Each file holds one subcommand's arguments and its `run`.

mod info;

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
    /// Print what an input holds: frames, cameras, elements, joints, clip length.
    Info(info::Args),
}

/// Runs one subcommand.
pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Info(a) => info::run(a),
    }
}
