//! `shaftcal sweep`: an ad-hoc recorded sweep of one axis with a face pair from the station's
//! theodolite at each position; the log, a CSV of the readings and the teardown as in a run, and
//! the same exit status (0 completed, 2 error, 3 aborted).

use std::fmt::Write as _;

use shaftcal_sim::bench::ShaftId;

use super::connect::ConnectError;
use super::guard::DriveError;
use super::record::{MeasurementRecord, set_aside_event, to_record_outcome};
use super::session::Session;
use super::signals::Shutdown;
use super::{RunError, Stop, catch_panics, new_run_folder, write_run_metadata, write_station};
use crate::config::BenchConfig;
use crate::procedure::bench::{Bench, BenchError, StationId, StepRequest, StopKind, Target};
use crate::procedure::measure::{Measurement, Role, Step};
use crate::procedure::requirements::Verdict;
use crate::record::messages::ProcedureEvent;
use crate::record::{self, Recorder, RecorderOptions};

/// The target a station autocollimates on in an ad-hoc sweep.
fn station_target(s: StationId) -> Target {
    use StationId as S;
    use Target as T;
    match s {
        S::S1 => T::PPlusX,
        S::S2 => T::C1PlusX,
        S::S3 => T::C2PlusX,
        S::S4 => T::C2PlusY,
        S::S5 | S::S5r => T::C1PlusY,
        S::S6 => T::PTop,
        S::S7 => T::MTop,
    }
}

/// What a sweep did.
#[derive(Debug)]
pub struct SweepSummary {
    /// Completed (PASS), ERROR or ABORTED.
    pub outcome: Verdict,
    /// A printable summary.
    pub text: String,
}

/// What to sweep (the flags of `shaftcal sweep`).
#[derive(Debug, Clone)]
pub struct SweepRequest {
    /// The bench configuration.
    pub config: std::path::PathBuf,
    /// The shaft to sweep.
    pub axis: ShaftId,
    /// First position, degrees.
    pub from: f64,
    /// Last position, degrees.
    pub to: f64,
    /// Step, degrees.
    pub step: f64,
    /// Station whose theodolite reads at each position (e.g. `S6`).
    pub station: String,
    /// Output folder; the configuration's `output_dir` when absent.
    pub out: Option<std::path::PathBuf>,
}

/// The sweep: see the module documentation.
pub async fn ad_hoc_sweep(args: &SweepRequest) -> Result<SweepSummary, RunError> {
    let mut shutdown = Shutdown::install().map_err(RunError::Signals)?;
    let cfg = BenchConfig::from_file(&args.config)?;
    let bad = |m: String| RunError::Io {
        path: args.config.clone(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, m),
    };
    let shaft = args.axis;
    let station = StationId::ALL
        .into_iter()
        .find(|s| s.key() == args.station)
        .ok_or_else(|| bad(format!("unknown station `{}`", args.station)))?;
    if !(args.step > 0.0) || !args.from.is_finite() || !args.to.is_finite() {
        return Err(bad("--step must be > 0 and --from, --to finite".into()));
    }
    let axis = match shaft {
        ShaftId::InsAzimuth => &cfg.axes.ins_azimuth,
        ShaftId::StarAzimuth => &cfg.axes.star_azimuth,
        ShaftId::StarPitch => &cfg.axes.star_pitch,
    };
    for v in [args.from, args.to] {
        if v < axis.min_deg || v > axis.max_deg {
            return Err(bad(format!(
                "{v}° is outside the {} limits [{}, {}]: nothing was moved",
                args.axis, axis.min_deg, axis.max_deg
            )));
        }
    }
    let positions = crate::gimbal::sweep_targets(args.from, args.to, args.step)
        .map_err(|e| bad(format!("{e}: nothing was moved")))?;
    let out_root = args.out.clone().unwrap_or_else(|| cfg.output_dir.clone());
    let (_, dir) = new_run_folder(&out_root, &format!("sweep-{}", args.axis))?;
    let recorder = Recorder::create(dir.join("sweep.mcap"), RecorderOptions::default())?;
    let _log = recorder.capture_log()?;
    let config_bytes = std::fs::read(&args.config).map_err(|source| RunError::Io {
        path: args.config.clone(),
        source,
    })?;
    write_run_metadata(&recorder, &cfg, &args.config, config_bytes)?;
    let mut csv =
        String::from("position_deg,actual_deg,hz_deg,zenith_deg,collimation_as,index_as\n");

    // The fallible body, then the teardown whatever it did.
    let mut session = Session::default();
    let sweep = SweepPlan {
        cfg: &cfg,
        shaft,
        station,
        positions: &positions,
    };
    let body = sweep.body(&recorder, &mut session, &mut shutdown, &mut csv);
    let result = catch_panics(body).await;
    let teardown = session.teardown().await;
    session.stop_devices().await;
    std::fs::write(dir.join("sweep.csv"), &csv).map_err(|source| RunError::Io {
        path: dir.clone(),
        source,
    })?;
    let problems = teardown.as_ref().map_or(&[][..], |t| &t.problems[..]);
    let outcome = match &result {
        Ok(()) if problems.is_empty() => Verdict::Pass,
        Err(s) => s.outcome(),
        Ok(()) => Verdict::Error,
    };
    let mut reason = result.as_ref().err().map(ToString::to_string);
    let mut kind = result
        .as_ref()
        .err()
        .map_or(StopKind::Completed, Stop::kind);
    if reason.is_none() && !problems.is_empty() {
        reason = Some(format!("teardown: {}", problems.join("; ")));
        kind = StopKind::TeardownFailed;
    }
    let finished = recorder.finish(&record::metadata::RunResult {
        outcome: to_record_outcome(outcome),
        kind,
        reason: reason.clone(),
        steps_passed: 0,
        steps_failed: 0,
    })?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "sweep of {} from {} to {} step {} read at {}: {} positions",
        args.axis,
        args.from,
        args.to,
        args.step,
        args.station,
        csv.lines().count() - 1
    );
    if let Some(e) = &reason {
        let _ = writeln!(s, "stopped: {e}");
    }
    if let Some(t) = &teardown {
        let _ = writeln!(s, "teardown: {}", t.summary());
    }
    let _ = writeln!(
        s,
        "  {}\n  {}",
        dir.join("sweep.csv").display(),
        finished.path.display()
    );
    Ok(SweepSummary { outcome, text: s })
}

struct SweepPlan<'a> {
    cfg: &'a BenchConfig,
    shaft: ShaftId,
    station: StationId,
    positions: &'a [f64],
}

impl SweepPlan<'_> {
    async fn body(
        &self,
        recorder: &Recorder,
        session: &mut Session,
        shutdown: &mut Shutdown,
        csv: &mut String,
    ) -> Result<(), BenchError> {
        tokio::select! {
            r = session.connect(self.cfg, recorder) => r?,
            _ = shutdown.recv() => return Err(BenchError::Aborted),
        }
        write_station(recorder, self.cfg, session, &self.cfg.station.operator)?;
        let meas = recorder
            .channel_on::<MeasurementRecord>(MeasurementRecord::TOPIC)
            .map_err(BenchError::record)?;
        let mut links = session.link_watch();
        let bench = session
            .bench
            .as_mut()
            .ok_or_else(|| BenchError::from(ConnectError::Gimbal(DriveError::NotConnected)))?;
        let target = station_target(self.station);
        let events = recorder
            .channel::<ProcedureEvent>()
            .map_err(BenchError::record)?;
        // Without its header line: a repeated sweep starts its table again.
        let table_start = csv.len();
        let mut attempt = 1u32;
        let mut k = 0;
        while let Some(&p) = self.positions.get(k) {
            let step = async {
                let actual = bench.move_shaft(self.shaft, p).await?;
                let pairs = bench.sight(self.station, target, 1).await?;
                Ok::<_, BenchError>((actual, pairs))
            };
            let r = tokio::select! {
                r = step => r,
                _ = shutdown.recv() => return Err(BenchError::Aborted),
                stop = links.lost() => return Err(stop.into()),
            };
            // The sweep is one step: "repeat" starts it again (what it measured stays in the log
            // as its attempt, set aside), "skip" ends it (ABORTED).
            if let Err(BenchError::StepInterrupted(StepRequest::Repeat)) = r {
                events
                    .log(&set_aside_event(
                        Step::AdHoc,
                        1,
                        attempt,
                        StepRequest::Repeat,
                        k,
                    ))
                    .map_err(BenchError::record)?;
                csv.truncate(table_start);
                attempt += 1;
                k = 0;
                continue;
            }
            let (actual, pairs) = r?;
            let mut shafts_deg = [0.0; 3];
            shafts_deg[self.shaft.index()] = actual;
            let m = Measurement {
                step: Step::AdHoc,
                role: Role::Sweep(k as u32),
                station: self.station,
                instrument: self
                    .cfg
                    .stations
                    .get(self.station.key())
                    .cloned()
                    .unwrap_or_default(),
                target,
                shafts_deg,
                index: k as u32,
                attempt,
                pairs,
            };
            let red = m.reduced();
            let _ = writeln!(
                csv,
                "{p},{actual},{},{},{},{}",
                red.hz.to_degrees(),
                red.zenith.to_degrees(),
                red.collimation_term.to_degrees() * 3600.0,
                red.index.to_degrees() * 3600.0
            );
            meas.log(&MeasurementRecord(m))
                .map_err(BenchError::record)?;
            k += 1;
        }
        Ok(())
    }
}
