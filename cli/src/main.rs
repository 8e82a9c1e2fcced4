//! `flatland`: the one binary of the Flatland batting system.
//!
//! This is glue: argument parsing and output. The model and planners live
//! in `flatland-core`; each subcommand parses its flags, calls the library,
//! and prints. Bad input prints one line on stderr and exits with status 2;
//! any other failure exits with status 1.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod args;
mod bench;
mod bench_load;
mod bench_rtt;
mod certs;
mod figures;
mod hop;
mod juggle;
mod plan;
mod record;
mod remote;
mod rig;
mod serve;
mod simulate;
mod view;
mod zargs;

/// Planning and control for batting a disk on a tilted air table.
#[derive(Debug, Parser)]
#[command(name = "flatland", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per run: the size difference between variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Run the batting model forward: bats, impact angles, final state,
    /// feasibility.
    Simulate(simulate::SimulateArgs),
    /// Plan one-bat, three-bat or N-bat controls from a state to a goal.
    Plan(plan::PlanArgs),
    /// Juggle with one-bat plans in closed loop in the model, replanning at
    /// each apex; prints the apex states.
    Juggle(juggle::JuggleArgs),
    /// Figure 8: the one-bat juggle's domain of attraction.
    Doa(juggle::DoaArgs),
    /// Planner speed and success, both methods side by side.
    Bench(bench::BenchArgs),
    /// Serve plans on zenoh (the planning service).
    Serve(serve::ServeArgs),
    /// Run a rig's bridge: the simulated rig (--sim) or a real one (--udp).
    Bridge(rig::BridgeArgs),
    /// The paper's Figures 5 to 11 from our planner and model, as PNG and SVG.
    Figures(figures::FiguresArgs),
    /// Draw a run recorded by `flatland demo --record FILE`.
    Plot(rig::PlotArgs),
    /// Set a rig's goal: juggle, reach or stop.
    Goal(rig::GoalArgs),
    /// The planner and a simulated bridge in one process over zenoh: a drop,
    /// a juggle, then the paper's Figure 9 goal.
    Demo(rig::DemoArgs),
    /// Make a CA and node certificates for zenoh's mutual TLS (deploy/).
    Certs(certs::CertsArgs),
    /// Record the network's messages (default flatland/**) to an MCAP file
    /// with their protobuf schemas, until Ctrl-C or SIGTERM.
    Record(record::RecordArgs),
    /// Publish an MCAP recording again with its recorded spacing, or
    /// (--plan) re-plan its estimates and compare with its plans.
    Replay(record::ReplayArgs),
    /// The planner, a simulated bow-leg hopper and its controller in one
    /// process over zenoh: across a course of stepping stones.
    Hop(hop::HopCourseArgs),
    /// The live view in the browser: the table, disk, batter, plan, goal,
    /// faults of every rig (and hopper) heard; --demo runs its own planner
    /// and simulated rig.
    View(view::ViewArgs),
}

/// How a subcommand failed: bad input (exit 2) or anything else (exit 1).
#[derive(Debug)]
pub enum Failure {
    /// The user's input was refused.
    Input(String),
    /// Something else went wrong.
    Other(anyhow::Error),
}

impl Failure {
    /// Bad input, with its error's message.
    pub fn input(e: impl std::fmt::Display) -> Self {
        Self::Input(e.to_string())
    }

    /// A scenario's failure: its refused options and files are bad input.
    pub fn scenario(e: flatland_scenarios::ScenarioError) -> Self {
        match e {
            flatland_scenarios::ScenarioError::Input(m) => Self::Input(m),
            flatland_scenarios::ScenarioError::Course(c) => Self::Input(c.to_string()),
            e => Self::Other(e.into()),
        }
    }
}

/// Print a value as one line of JSON on stdout.
pub fn print_json(value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string(value).map_err(|e| Failure::Other(e.into()))?;
    println!("{text}");
    Ok(())
}

/// A multi-threaded tokio runtime for the networked subcommands.
pub fn runtime() -> Result<tokio::runtime::Runtime, Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Other(e.into()))
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Juggle(a) => juggle::run_juggle(a),
        Command::Doa(a) => juggle::run_doa(a),
        Command::Bench(a) => bench::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Bridge(a) => rig::run_bridge(a),
        Command::Goal(a) => rig::run_goal(a),
        Command::Figures(a) => figures::run(a),
        Command::Plot(a) => rig::run_plot(a),
        Command::Demo(a) => rig::run_demo(a),
        Command::Certs(a) => certs::run(a),
        Command::Record(a) => record::run(a),
        Command::Replay(a) => record::run_replay(a),
        Command::Hop(a) => hop::run_course(a),
        Command::View(a) => view::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_command_line_is_well_formed() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
