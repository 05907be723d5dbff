//! One logging setup for every drysim binary: `tracing` to standard error.
//!
//! The level comes from `DRYSIM_LOG` (e.g. `DRYSIM_LOG=debug`), default `info`. iceoryx2's own
//! log goes through the same subscriber (its `tracing` feature).

/// Installs the global subscriber; safe to call more than once.
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("DRYSIM_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    use std::io::IsTerminal;
    let _ = tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// An error and its sources on one line, `: `-separated, as every drysim binary logs the error
/// it exits with. A source whose text the message already holds is not repeated: many errors
/// print their source themselves (`cannot read {path}: {source}`) and still expose it as
/// [`std::error::Error::source`] for callers that walk the chain.
///
/// ```
/// #[derive(Debug, thiserror::Error)]
/// #[error("cannot read run.toml: {0}")]
/// struct Read(#[source] std::io::Error);
/// #[derive(Debug, thiserror::Error)]
/// #[error("config")]
/// struct Config(#[source] Read);
/// let e = Config(Read(std::io::Error::other("no such file")));
/// assert_eq!(output::logging::report(&e), "config: cannot read run.toml: no such file");
/// ```
pub fn report(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        let part = e.to_string();
        if !text.contains(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        source = e.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::report;

    #[derive(Debug, thiserror::Error)]
    #[error("{what}")]
    struct Layer {
        what: &'static str,
        #[source]
        source: Option<Box<Layer>>,
    }

    fn chain(parts: &[&'static str]) -> Layer {
        let mut layer: Option<Box<Layer>> = None;
        for &what in parts.iter().rev() {
            layer = Some(Box::new(Layer {
                what,
                source: layer,
            }));
        }
        *layer.expect("at least one layer")
    }

    /// Every source is named once, in order; one already printed by its parent is skipped, and
    /// the walk goes on below it.
    #[test]
    fn every_source_once_in_order() {
        assert_eq!(report(&chain(&["a"])), "a");
        assert_eq!(
            report(&chain(&["run", "step 3", "nan"])),
            "run: step 3: nan"
        );
        assert_eq!(
            report(&chain(&[
                "cannot write x: disk full",
                "disk full",
                "errno 28"
            ])),
            "cannot write x: disk full: errno 28"
        );
    }
}
