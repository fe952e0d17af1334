//! The library's progress events drawn as bars on stderr: one bar per step, hidden by `-q`
//! (and by indicatif when stderr is not a terminal). Notes always go to stderr.

use indicatif::{ProgressBar, ProgressStyle};
use riggs::progress::Event;
use std::sync::Mutex;

/// How the CLI talks to the user beyond its results.
pub struct Ui {
    /// Hide progress bars.
    pub quiet: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl Ui {
    /// Bars shown unless `quiet`.
    pub fn new(quiet: bool) -> Self {
        Ui {
            quiet,
            bar: Mutex::new(None),
        }
    }

    /// Shows one event.
    pub fn show(&self, e: Event) {
        let mut bar = self.bar.lock().unwrap_or_else(|p| p.into_inner());
        match e {
            Event::Start { step, total } => {
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
                if !self.quiet {
                    *bar = Some(new_bar(step, total));
                }
            }
            Event::Advance { done, status, .. } => {
                if let Some(b) = bar.as_ref() {
                    b.set_position(done);
                    if let Some(s) = status {
                        b.set_prefix(s);
                    }
                }
            }
            Event::Finish { .. } => {
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
            }
            Event::Note(n) => match bar.as_ref() {
                Some(b) => b.suspend(|| eprintln!("note: {n}")),
                None => eprintln!("note: {n}"),
            },
        }
    }

    /// Prints a line of results on stdout without tearing the bar.
    pub fn println(&self, line: &str) {
        let bar = self.bar.lock().unwrap_or_else(|p| p.into_inner());
        match bar.as_ref() {
            Some(b) => b.suspend(|| println!("{line}")),
            None => println!("{line}"),
        }
    }

    /// The callback the library reports to.
    pub fn sink(&self) -> impl Fn(Event) + Sync + '_ {
        move |e| self.show(e)
    }
}

/// A bar of `total` steps labelled `step` (a spinner when the total is unknown).
fn new_bar(step: &str, total: u64) -> ProgressBar {
    if total == 0 {
        let b = ProgressBar::new_spinner();
        b.set_message(step.to_string());
        b.enable_steady_tick(std::time::Duration::from_millis(200));
        return b;
    }
    let b = ProgressBar::new(total);
    b.set_style(
        ProgressStyle::with_template(
            "{msg:>12} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta} {prefix}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b.set_message(step.to_string());
    b
}
