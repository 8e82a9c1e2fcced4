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
