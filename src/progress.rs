//! Progress as messages to the caller: long steps report what they are doing, and the
//! caller decides how to show it (the CLI draws bars, a library user may log or ignore).
//! The library itself never draws.

/// One report from a long step.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A step began, with the number of units it will do (0: unknown).
    Start {
        /// What it is ("reconstruct", "rig", "fine-tune", "synth").
        step: &'static str,
        /// Units of work (iterations, images).
        total: u64,
    },
    /// Units done so far in the current step, with a short status line when there is one
    /// ("loss 0.0123 psnr 25.10 dB").
    Advance {
        /// The step.
        step: &'static str,
        /// Units done, counted from the step's start (a resumed run starts above 0).
        done: u64,
        /// A status line.
        status: Option<String>,
    },
    /// The step ended.
    Finish {
        /// The step.
        step: &'static str,
    },
    /// Something the user should read: a metric that could not be computed, a choice made
    /// from the data ("up axis: +z").
    Note(String),
}

/// Where events go: a shared callback, so rayon workers may report too.
pub type Progress<'a> = &'a (dyn Fn(Event) + Sync);

/// A sink that drops every event.
pub fn silent(_: Event) {}
