//! The `riggs` command line: parse, call the library, print. Each subcommand lives in
//! `src/cli/<name>.rs`.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    let ui = cli::progress::Ui::new(args.quiet);
    match cli::run(args.command, &ui) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", message(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text is already in
/// the message (library errors that quote their source would otherwise print it twice).
fn message(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain().map(|c| c.to_string()) {
        if out.is_empty() {
            out = cause;
        } else if !out.contains(&cause) {
            out = format!("{out}: {cause}");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    #[test]
    fn riggs_rig_without_flags_fits_with_the_library_defaults() {
        let cli =
            crate::cli::Cli::try_parse_from(["riggs", "rig", "in.glb", "--out", "r"]).unwrap();
        let crate::cli::Command::Rig(a) = cli.command else {
            panic!("not the rig command")
        };
        assert_eq!(a.options().unwrap(), riggs::rig::RigOptions::default());
    }

    #[test]
    fn a_cause_already_quoted_is_not_repeated() {
        #[derive(Debug, thiserror::Error)]
        #[error("proxy mesh: {0}")]
        struct Quoting(#[source] std::io::Error);
        let io = || std::io::Error::other("no faces");
        let e = anyhow::Error::new(Quoting(io())).context("rig.json: refusing to export");
        assert_eq!(
            super::message(&e),
            "rig.json: refusing to export: proxy mesh: no faces"
        );
        let plain = anyhow::Error::new(io()).context("reading x");
        assert_eq!(super::message(&plain), "reading x: no faces");
    }
}
