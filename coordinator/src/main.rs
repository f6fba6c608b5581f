//! `coordinator`: the clock coordinator of a multi-process run, its launcher, the in-process
//! simulator, the scenario scaffolder, the accuracy planner and the after-run report. This binary only wires library
//! code together.

mod analysis;
mod checkpoints;
mod clean;
mod cli;
mod clock;
mod launch;
mod limits;
mod observe;
mod output_dir;
mod plan;
mod record;
mod recovery;
mod report;
mod scaffold;
mod simulate;

use clap::Parser;
use std::process::ExitCode;

fn summarize(args: &cli::SummarizeArgs) -> anyhow::Result<()> {
    let scenario = cli::load_scenario(&args.scenario)?;
    let _out = output_dir::claim_to_read(&args.out, "coordinator summarize")?;
    let missing = analysis::missing_private_files(&scenario);
    if !missing.is_empty() {
        analysis::record_missing(&args.out, &missing)?;
        println!(
            "the private files of agents {missing:?} are not here: summary.json records them as missing and holds no centralised result (z*, errors); summarize where every private file is"
        );
        return Ok(());
    }
    let summary = analysis::complete_summary(&scenario, &args.out)?;
    print!("{}", analysis::table(&summary));
    Ok(())
}

fn keygen(args: &cli::KeygenArgs) -> anyhow::Result<()> {
    let key = dptco_zenoh::run_key::generate()?;
    dptco_zenoh::run_key::write(&args.out, &key)?;
    println!(
        "wrote a run key to {}: copy it to every host of the run and pass --run-key {} to each process",
        args.out.display(),
        args.out.display()
    );
    Ok(())
}

/// The error and its causes, as `{:#}` prints them, less a cause that its outer message
/// already ends with (an error that quotes its own source would otherwise show it twice).
fn message(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.is_empty() {
            text = part;
        } else if !text.ends_with(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
    }
    text
}

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    cli.log_format.init();
    let result = match cli.command {
        cli::Command::Simulate(args) => simulate::run(&args),
        cli::Command::Scaffold(args) => scaffold::run(&args),
        cli::Command::Plan(args) => plan::run(&args),
        cli::Command::Run(args) => clock::run(&args),
        cli::Command::Launch(args) => launch::run(&args, cli.log_format),
        cli::Command::Clean => clean::run(),
        cli::Command::Summarize(args) => summarize(&args),
        cli::Command::Record(args) => record::run(&args),
        cli::Command::Recording(args) => record::tables(&args),
        cli::Command::Observe(args) => observe::run(&args),
        cli::Command::Report(args) => report::run(&args),
        cli::Command::Keygen(args) => keygen(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coordinator: error: {}", message(&e));
            ExitCode::from(cli::exit_code(&e))
        }
    }
}
