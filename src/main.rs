use clap::Parser;

fn main() {
    let cli = siroh::cli::Cli::parse();
    if let Err(e) = siroh::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
