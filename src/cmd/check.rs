//! `shaftcal check CONFIG` (also `probe`): identify every instrument and drive, read-only.

use std::path::Path;
use std::process::ExitCode;

use shaftcal::canopen::NodeId;
use shaftcal::canopen::probe::probe_drive;
use shaftcal::config::BenchConfig;
use shaftcal::geocom::Client;
use shaftcal::run::connect::client_options;

use super::status;

/// `shaftcal check CONFIG` (also `probe`): validate the configuration, then connect read-only
/// (identify every instrument and drive: nothing enabled, nothing moved) and print one JSON line
/// per theodolite and per drive; exit 0 when everything answered and is the device the
/// configuration names (`serial`, `model`, `device_name`), 2 otherwise. The devices are reached
/// as a run reaches them ([`shaftcal::run::devices`]): with `backend = "sim"` the simulated bench
/// is started in-process and checked over its pseudo-terminals (or in memory).
pub async fn run(config: &Path) -> anyhow::Result<ExitCode> {
    let cfg = BenchConfig::from_file(config)?;
    // The devices as a run reaches them (the simulated ones started for the check).
    let devices = shaftcal::run::devices::open(&cfg)?;
    let mut all_ok = true;
    for (name, t) in &cfg.theodolites {
        let port = devices.theodolite_address(name, t);
        let identified = async {
            let link = devices.open_theodolite(name, t).await?;
            Client::connect(link, client_options(t))
                .await?
                .identify()
                .await
        };
        match identified.await {
            Ok(info) => match shaftcal::run::connect::check_instrument(name, &port, t, &info) {
                Ok(()) => {
                    emit(&serde_json::json!({"theodolite": name, "port": port, "info": info}))
                }
                Err(e) => {
                    all_ok = false;
                    emit(
                        &serde_json::json!({"theodolite": name, "port": port, "info": info, "error": e.to_string(), "kind": e.stop_kind()}),
                    );
                }
            },
            Err(e) => {
                all_ok = false;
                emit(
                    &serde_json::json!({"theodolite": name, "port": port, "error": e.to_string(), "kind": e.stop_kind()}),
                );
            }
        }
    }
    let link = devices.can_link_name(&cfg);
    match devices.open_can(&cfg).await {
        Ok((master, tasks)) => {
            for (axis, a) in cfg.axes.iter() {
                let Some(node) = NodeId::new(a.node_id) else {
                    continue;
                };
                let (report, error) =
                    probe_drive(&master, node, cfg.can.heartbeat_timeout_ms).await;
                let error = error.or_else(|| {
                    shaftcal::gimbal::axis::check_identity(
                        &shaftcal::run::connect::gimbal_axis(axis, a),
                        node,
                        report.identity.map(|i| i.serial),
                        report.device_name.as_deref(),
                    )
                    .err()
                    .map(|e| e.to_string())
                });
                all_ok &= error.is_none();
                emit(
                    &serde_json::json!({"axis": axis, "can": link, "node": report, "error": error}),
                );
            }
            tasks.shutdown().await;
        }
        Err(e) => {
            all_ok = false;
            emit(&serde_json::json!({"can": link, "error": e.to_string(), "kind": e.stop_kind()}));
        }
    }
    devices.stop();
    Ok(if all_ok {
        ExitCode::SUCCESS
    } else {
        status::error()
    })
}

/// One line of `probe`'s report on standard output. A reader who closed the pipe loses the
/// report, not the probe: its outcome is the exit status.
fn emit(line: &serde_json::Value) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stdout().lock(), "{line}");
}
