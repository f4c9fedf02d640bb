//! Error helpers shared by the subcommands.

/// One line for an error whose message already names its cause (the dataset and import errors carry their I/O
/// cause both in the message and as `source`; `{:#}` would print it twice).
pub(crate) fn flat(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}
