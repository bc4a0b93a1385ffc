//! The session: everything a run connects to (the bench's devices as `backend` chose them, the
//! theodolites, the CAN master and the drive guard, the bench), connected in that order and taken
//! down in [`Session::teardown`] and [`Session::stop_devices`].

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::Mutex;

use super::connect::{ConnectError, check_instrument, client_options};
use super::devices::{self, Devices, TheodoliteLink};
use super::guard::{DriveError, DriveGuard, TeardownReport};
use super::link::{InMotion, LinkWatch};
use super::motion::GimbalMotion;
use super::record::{angle_record, exchange_record, hex};
use crate::canopen::master::{Master, MasterTasks};
use crate::config::{BenchConfig, CanTransport};
use crate::geocom::{Client, InstrumentInfo};
use crate::gimbal::ShaftId;
use crate::hil::{BenchRecord, HilBench};
use crate::procedure::bench::BenchError;
use crate::record::{self, Recorder};
use crate::simbench::fault::FaultInjection;

/// The bench as a run drives it.
pub(crate) type RunBench = HilBench<TheodoliteLink, FaultInjection<GimbalMotion>>;

/// Everything connected for a run.
#[derive(Default)]
pub(crate) struct Session {
    /// The bench's devices, as `backend` chose them.
    devices: Option<Box<dyn Devices>>,
    identities: BTreeMap<String, InstrumentInfo>,
    ports: BTreeMap<String, String>,
    drive_ids: Vec<serde_json::Value>,
    pub(crate) bench: Option<RunBench>,
    drives: Option<Arc<Mutex<DriveGuard>>>,
    master: Option<(Master, MasterTasks)>,
    /// The shaft being moved (the motion marks it; the drive watch reads it).
    in_motion: InMotion,
}

impl Session {
    /// Connect everything. The drive guard exists from the moment the CAN master runs, so a
    /// failure (or a cancellation) anywhere after leaves the drives to [`Session::teardown`].
    pub(crate) async fn connect(
        &mut self,
        cfg: &BenchConfig,
        recorder: &Recorder,
    ) -> Result<(), ConnectError> {
        let devices = self.devices.insert(devices::open(cfg)?);
        let mut clients = BTreeMap::new();
        for (name, t) in &cfg.theodolites {
            let port = devices.theodolite_address(name, t);
            let failed = |identify, source| ConnectError::Theodolite {
                name: name.clone(),
                port: port.clone(),
                identify,
                source,
            };
            let link = devices
                .open_theodolite(name, t)
                .await
                .map_err(|e| failed(false, e))?;
            let mut c = Client::connect(link, client_options(t))
                .await
                .map_err(|e| failed(false, e))?;
            let info = c.identify().await.map_err(|e| failed(true, e))?;
            check_instrument(name, &port, t, &info)?;
            self.identities.insert(name.clone(), info);
            self.ports.insert(name.clone(), port);
            clients.insert(name.clone(), c);
        }
        let (master, tasks) = devices.open_can(cfg).await?;
        self.master = Some((master.clone(), tasks));
        // Every CAN frame into the log.
        let frames = recorder.channel::<record::messages::CanFrame>()?;
        let mut rx = master.frame_records();
        let iface = match cfg.can.transport {
            CanTransport::Slcan => "slcan".to_string(),
            CanTransport::Socketcan => cfg.can.interface.clone().unwrap_or_default(),
        };
        tokio::spawn(async move {
            while let Ok(f) = rx.recv().await {
                let _ = frames.log(&record::messages::CanFrame {
                    interface: iface.clone(),
                    direction: match f.direction {
                        crate::canopen::master::FrameDirection::Rx => {
                            record::messages::Direction::Rx
                        }
                        crate::canopen::master::FrameDirection::Tx => {
                            record::messages::Direction::Tx
                        }
                    },
                    id: f.id,
                    extended: f.extended,
                    rtr: f.remote,
                    dlc: f.data.len() as u8,
                    data_hex: hex(&f.data),
                });
            }
        });
        let gcfg = devices.gimbal_config(cfg);
        let guard = Arc::new(Mutex::new(DriveGuard::new(master.clone(), &gcfg)));
        self.drives = Some(guard.clone());
        let mut g = guard.lock().await;
        g.connect(gcfg).await?;
        let gimbal = g.gimbal().ok_or(DriveError::NotConnected)?;
        for a in ShaftId::ALL {
            let ax = gimbal.axis(a);
            self.drive_ids.push(serde_json::json!({
                "axis": a.as_str(),
                "node_id": ax.node().get(),
                "device_name": ax.device_name(),
                "device_type": format!("0x{:08X}", ax.device_type()),
                "identity": ax.identity(),
                "drive_limits_deg": ax.drive_limits_deg(),
            }));
        }
        drop(g);
        let status = recorder.channel::<record::messages::AxisStatus>()?;
        let fault = devices.fault(cfg);
        let transforms = recorder.channel()?;
        let motion = FaultInjection::new(
            GimbalMotion::new(guard, status, transforms, self.in_motion.clone()),
            fault,
        );
        let operator = devices.operator(cfg);
        let exchanges = recorder.channel::<record::messages::TheodoliteExchange>()?;
        let angles = recorder.channel::<record::messages::AngleMeasurement>()?;
        let events = recorder.channel::<record::messages::ProcedureEvent>()?;
        let names: BTreeMap<String, String> = self
            .identities
            .iter()
            .map(|(k, i)| (k.clone(), format!("{k} {} #{}", i.name, i.serial)))
            .collect();
        let record = Box::new(move |r: BenchRecord| -> Result<(), BenchError> {
            let res = match r {
                BenchRecord::Exchanges {
                    instrument,
                    exchanges: xs,
                } => {
                    let who = names.get(&instrument).cloned().unwrap_or(instrument);
                    xs.iter()
                        .try_for_each(|x| exchanges.log(&exchange_record(&who, x)))
                }
                BenchRecord::TwoFace {
                    instrument,
                    reading,
                    ..
                } => {
                    let who = names.get(&instrument).cloned().unwrap_or(instrument);
                    [&reading.face_one, &reading.face_two]
                        .into_iter()
                        .try_for_each(|a| angles.log(&angle_record(&who, a)))
                }
                BenchRecord::Operator(text) => events.log(&record::messages::ProcedureEvent {
                    kind: record::messages::EventKind::Prompt,
                    step: String::new(),
                    step_index: 0,
                    attempt: 1,
                    text: Some(text),
                    outcome: None,
                }),
                BenchRecord::Answer(answer) => events.log(&record::messages::ProcedureEvent {
                    kind: record::messages::EventKind::Answer,
                    step: String::new(),
                    step_index: 0,
                    attempt: 1,
                    text: Some(answer.as_str().to_string()),
                    outcome: None,
                }),
            };
            res.map_err(BenchError::record)
        });
        use crate::plan::actions::{
            actions, expected_alignment_attempts, operator_prompts, placements,
        };
        let planned = operator_prompts(cfg, &actions(cfg, expected_alignment_attempts(cfg)));
        let a = &cfg.axes;
        let park = [
            a.ins_azimuth.park_deg,
            a.star_azimuth.park_deg,
            a.star_pitch.park_deg,
        ];
        self.bench = Some(
            HilBench::new(clients, cfg.stations.clone(), operator, motion, record)
                .with_plan(planned, park)
                .with_placements(placements(cfg)),
        );
        Ok(())
    }

    pub(crate) fn instrument_records(&self) -> Vec<record::metadata::Instrument> {
        let mut v: Vec<record::metadata::Instrument> = self
            .identities
            .iter()
            .map(|(k, i)| record::metadata::Instrument {
                role: format!("theodolite {k}"),
                model: i.name.clone(),
                serial: i.serial.to_string(),
                firmware: i.firmware.as_ref().map(ToString::to_string),
                port: self.ports.get(k).cloned(),
                calibration_due: None,
            })
            .collect();
        for d in &self.drive_ids {
            v.push(record::metadata::Instrument {
                role: format!("drive {}", d["axis"].as_str().unwrap_or("")),
                model: d["device_name"].as_str().unwrap_or("").to_string(),
                serial: d["identity"]["serial"].to_string(),
                firmware: None,
                port: Some(format!("CANopen node {}", d["node_id"])),
                calibration_due: None,
            });
        }
        v
    }

    pub(crate) fn identities_json(&self) -> serde_json::Value {
        serde_json::json!({
            "theodolites": self.identities,
            "ports": self.ports,
            "drives": self.drive_ids,
        })
    }

    /// Watch every drive's link and faults (a fault of the drive being moved is its move's).
    pub(crate) fn link_watch(&self) -> LinkWatch {
        match (&self.master, &self.drives) {
            (Some((m, _)), Some(g)) => match g.try_lock() {
                Ok(g) => LinkWatch::with_motion(
                    m,
                    g.nodes().iter().map(|(shaft, _, id)| (*shaft, *id)),
                    self.in_motion.clone(),
                ),
                Err(_) => LinkWatch::none(),
            },
            _ => LinkWatch::none(),
        }
    }

    /// Tear the drives down (see [`DriveGuard::teardown`]); nothing to do without a CAN master.
    pub(crate) async fn teardown(&mut self) -> Option<TeardownReport> {
        match &self.drives {
            Some(g) => Some(g.lock().await.teardown().await),
            None => None,
        }
    }

    pub(crate) fn motion_time(&self) -> Duration {
        self.bench
            .as_ref()
            .and_then(|b| b.with_motion(|m| m.inner().motion))
            .unwrap_or(Duration::ZERO)
    }

    pub(crate) fn measuring(&self) -> Duration {
        self.bench
            .as_ref()
            .map_or(Duration::ZERO, |b| b.measuring())
    }

    /// Stop the master and the simulated devices (after the teardown).
    pub(crate) async fn stop_devices(&mut self) {
        self.bench = None;
        self.drives = None;
        if let Some((_, tasks)) = self.master.take() {
            tasks.shutdown().await;
        }
        if let Some(d) = self.devices.take() {
            d.stop();
        }
    }
}
