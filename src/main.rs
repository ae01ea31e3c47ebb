//! The `vigil` command line: parses, calls the library, prints. No algorithm lives here.

mod cli;

use clap::{Parser, Subcommand};
use vigil::error::error_line;

#[derive(Parser, Debug)]
#[command(
    name = "vigil",
    version,
    about = "GPU perception pipelines: sonar CML and stereo VISTA, with MATRIX planning"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Adapter, backend, driver and limits (or "CPU reference").
    Info,
    /// Run every pipeline on the bundled assets/ and write outputs and figures.
    Demo(cli::demo::DemoArgs),
    /// Time every stage on the current adapter.
    Bench(cli::bench::BenchArgs),
    /// MATRIX planning layers: closed-loop simulation.
    #[command(subcommand)]
    Matrix(cli::matrix::MatrixCmd),
    /// Sonar frame tools: segment frames into blobs.
    #[command(subcommand)]
    Sonar(cli::sonar::SonarCmd),
    /// Simulators writing sequences with ground truth.
    #[command(subcommand)]
    Sim(cli::sim::SimCmd),
    /// Sonar Concurrent Mapping and Localisation: MHT + stochastic map.
    #[command(subcommand)]
    Cml(cli::cml::CmlCmd),
    /// Stereo: SAD disparity (optionally rectified from a calibration) and evaluation.
    #[command(subcommand)]
    Stereo(cli::stereo::StereoCmd),
    /// Robot logs (MCAP, ROS 2 bags): list what vigil can read.
    #[command(subcommand)]
    Mcap(cli::mcap::McapCmd),
    /// VISTA stereo obstacle detection: the whole pipeline over a stereo sequence.
    #[command(subcommand)]
    Vista(cli::vista::VistaCmd),
}

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Command::Info => cli::info::run(),
        Command::Demo(a) => cli::demo::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Matrix(c) => cli::matrix::run(c),
        Command::Sonar(c) => cli::sonar::run(c),
        Command::Sim(c) => cli::sim::run(c),
        Command::Cml(c) => cli::cml::run(c),
        Command::Stereo(c) => cli::stereo::run(c),
        Command::Vista(c) => cli::vista::run(c),
        Command::Mcap(c) => cli::mcap::run(c),
    };
    if let Err(e) = r {
        eprintln!("vigil: error: {}", error_line(&e));
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn error_chain_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory");
        let e = anyhow::Error::new(vigil::stereo::StereoError::Io {
            path: "x.pfm".into(),
            source: io,
        });
        let l = super::error_line(&e);
        assert_eq!(l, "x.pfm: cannot read: No such file or directory");
        let e = anyhow::anyhow!("inner cause").context("outer");
        assert_eq!(super::error_line(&e), "outer: inner cause");
    }
}
