//! `flatland record`: glue around `flatland_client::record`.

use clap::Args;
use flatland_client::record::{McapFile, RecordOptions, RecordSummary, record};

use crate::Failure;
use crate::zargs::{Role, ZenohArgs};

/// Record the network's messages to an MCAP file.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Key expressions to record.
    #[arg(long = "keys", num_args = 1.., default_value = "flatland/**")]
    pub keys: Vec<String>,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: String,
    /// Stop after this many seconds (default: at Ctrl-C or SIGTERM).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Print the final tally as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn progress_line(s: &RecordSummary) -> String {
    let per: Vec<String> = s
        .channels
        .iter()
        .map(|(k, c)| format!("{k} {} msgs {} B", c.messages, c.bytes))
        .collect();
    format!(
        "record: {} messages ({} flushed, {} skipped){}{}",
        s.messages,
        s.flushed_messages,
        s.skipped,
        if per.is_empty() { "" } else { "; " },
        per.join("; ")
    )
}

/// Run `flatland record`.
pub fn run(a: &RecordArgs) -> Result<(), Failure> {
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            return Err(Failure::Input("--seconds must be > 0".into()));
        }
    }
    let zc = a
        .zenoh
        .to_config(Role::Connect)
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    let opts = RecordOptions {
        keys: a.keys.clone(),
        ..RecordOptions::default()
    };
    let file =
        McapFile::create(std::path::Path::new(&a.out)).map_err(|e| Failure::Other(e.into()))?;
    let seconds = a.seconds;
    let rt = crate::runtime()?;
    let summary = rt.block_on(async move {
        let session = zenoh::open(zc)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
        let stop = async move {
            match seconds {
                Some(s) => tokio::select! {
                    () = tokio::time::sleep(std::time::Duration::from_secs_f64(s)) => {}
                    () = crate::serve::shutdown_signal() => {}
                },
                None => crate::serve::shutdown_signal().await,
            }
        };
        // A progress line every 5 flushes (5 s).
        let mut n = 0u32;
        let progress = move |s: &RecordSummary| {
            n += 1;
            if n % 5 == 0 {
                eprintln!("{}", progress_line(s));
            }
        };
        let r = record(&session, file, &opts, stop, progress).await;
        let _ = session.close().await;
        r.map_err(|e| Failure::Other(e.into()))
    })?;
    eprintln!("{}", progress_line(&summary));
    eprintln!(
        "recorded {} messages on {} channels to {} ({} bytes)",
        summary.messages,
        summary.channels.len(),
        summary.path,
        summary.file_bytes
    );
    if a.json {
        crate::print_json(&summary)?;
    }
    Ok(())
}

/// Publish a recording again, or re-plan its estimates.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP file (from `flatland record` or `demo --record`).
    pub file: String,
    /// Speed: 2 plays twice as fast.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Only these key expressions (default: every protocol key recorded).
    #[arg(long = "keys", num_args = 1..)]
    pub keys: Vec<String>,
    /// Start again from the beginning at the end, until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Publish nothing: re-plan every recorded estimate with this build's
    /// planner and report how its plans differ from the recorded ones.
    #[arg(long)]
    pub plan: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `flatland replay`.
pub fn run_replay(a: &ReplayArgs) -> Result<(), Failure> {
    let msgs = flatland_client::record::read(std::path::Path::new(&a.file))
        .map_err(|e| Failure::Input(e.to_string()))?;
    if a.plan {
        let r = flatland_scenarios::record::replan(&msgs);
        if a.json {
            return crate::print_json(&r);
        }
        println!(
            "{} estimates, {} recorded plans, {} plans today; {} compared, {} with the same bats (times within 1 ms, velocities within 1e-3 rad/s), {} answered by one side only",
            r.estimates, r.recorded_plans, r.replanned, r.compared, r.same_bats, r.answered_by_one
        );
        println!(
            "first bat time |difference|: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; objective |difference|: p50 {:.2e}, max {:.2e}",
            r.first_bat_ms.p50,
            r.first_bat_ms.p99,
            r.first_bat_ms.max,
            r.objective_diff.p50,
            r.objective_diff.max
        );
        return Ok(());
    }
    if !(a.rate.is_finite() && a.rate > 0.0) {
        return Err(Failure::Input("--rate must be > 0".into()));
    }
    let zc = a
        .zenoh
        .to_config(Role::Connect)
        .map_err(|e| Failure::Input(format!("{e:#}")))?;
    let rt = crate::runtime()?;
    let sent = rt.block_on(async {
        let session = zenoh::open(zc)
            .await
            .map_err(|e| Failure::Other(anyhow::anyhow!("opening zenoh session: {e}")))?;
        // Let the session meet its peers before the first message.
        tokio::time::sleep(std::time::Duration::from_millis(500)).await;
        let r = flatland_client::record::replay(
            &session,
            &msgs,
            a.rate,
            a.repeat,
            &a.keys,
            crate::serve::shutdown_signal(),
        )
        .await;
        let _ = session.close().await;
        r.map_err(|e| Failure::Other(e.into()))
    })?;
    eprintln!("replayed {sent} messages from {}", a.file);
    Ok(())
}
