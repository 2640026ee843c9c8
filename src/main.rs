use clap::Parser;

fn main() {
    let cli = match siroh::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            // Bad arguments: clap's first line ("error: ...") alone, as every other error.
            let text = e.to_string();
            let line = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("error: bad arguments");
            eprintln!("{line}");
            std::process::exit(2);
        }
    };
    if let Err(e) = siroh::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
