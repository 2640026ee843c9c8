//! `siroh info`.
use super::CliResult;

/// Arguments of `siroh info`.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

/// Run `siroh info`.
pub fn run(_args: &InfoArgs) -> CliResult {
    Err("siroh info: not built yet".into())
}
