fn main() {
    let cli = match siroh::cli::Cli::parse_args(std::env::args_os()) {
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
            siroh::out::eline(format_args!("{}", siroh::text::escape_control(line)));
            std::process::exit(2);
        }
    };
    let result = siroh::cli::run(cli);
    // Standard output may have failed along the way (siroh::out): a broken pipe is the reader
    // having gone, so exit quietly; any other failure is an error of its own.
    siroh::out::flush();
    if let Err(e) = result {
        // One printable line whatever the message quotes (control characters escaped).
        siroh::out::eline(format_args!(
            "error: {}",
            siroh::text::escape_control(&e.to_string())
        ));
        std::process::exit(1);
    }
    if let Some(e) = siroh::out::stdout_failure() {
        siroh::out::eline(format_args!("error: writing to standard output: {e}"));
        std::process::exit(1);
    }
}
