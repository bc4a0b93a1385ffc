//! The GeoCOM driver against the simulated instrument over an in-memory duplex, on tokio's
//! paused clock: timeouts, retries, positioning and late replies take no real time, and every
//! injected fault must end in a retry that succeeds or in a typed error.

use std::f64::consts::{FRAC_PI_2, PI};
use std::future::Future;
use std::time::Duration;

use nalgebra::Vector3;
use shaftcal::geocom::{
    AttemptOutcome, Client, ClientOptions, Error, Face, InclineMode, LinkError, NoOperator,
    Operator, OperatorError, grc,
};
use shaftcal::sim::bench::{ShaftId, ShaftState};
use shaftcal::sim::geocom::{
    Fault, ScheduledFault, ServeEnd, SimTheodolite, TheodoliteConfig, Trigger, serve,
};
use shaftcal::sim::model::rot::{as_to_rad, rad_to_as, wrap_pi};
use shaftcal::sim::theodolite::{BenchTruth, Face as SimFace, InstrumentErrors, Mirror, Sighting};
use tokio::io::DuplexStream;
use tokio::task::JoinHandle;
use tokio::time::Instant;

type Server = JoinHandle<std::io::Result<ServeEnd>>;

fn opts() -> ClientOptions {
    ClientOptions {
        timeout: Duration::from_secs(5),
        motion_timeout: Duration::from_secs(70),
        retries: 2,
        ..ClientOptions::default()
    }
}

fn level_target() -> Sighting {
    Sighting::fixed(Vector3::new(1.0, 0.2, -0.05))
}

async fn start(
    cfg: TheodoliteConfig,
    copts: ClientOptions,
) -> (Client<DuplexStream>, SimTheodolite, Server) {
    let (a, b) = tokio::io::duplex(4096);
    let sim = SimTheodolite::new(cfg, ShaftState::default());
    sim.set_target(Some(level_target()));
    let server = tokio::spawn(serve(b, sim.clone()));
    let client = Client::connect(a, copts).await.expect("connect");
    (client, sim, server)
}

/// The simulated operator: turns the non-motorized simulated instrument when asked.
struct SimOperator(SimTheodolite, u32);

impl Operator for SimOperator {
    fn turn_to_face(
        &mut self,
        _face: Face,
    ) -> impl Future<Output = Result<(), OperatorError>> + Send {
        self.0.operator_change_face();
        self.1 += 1;
        std::future::ready(Ok(()))
    }
}

fn outcomes(c: &mut Client<DuplexStream>) -> Vec<AttemptOutcome> {
    c.take_exchanges()
        .0
        .into_iter()
        .map(|e| e.outcome)
        .collect()
}

#[tokio::test(start_paused = true)]
async fn identify_reports_the_configured_instrument() {
    let (mut c, _sim, _server) = start(TheodoliteConfig::default(), opts()).await;
    let info = c.identify().await.unwrap();
    assert_eq!(info.name, "TM30");
    assert_eq!(info.serial, 362_514);
    assert_eq!(info.motorized, Some(true));
    let device = info.device.unwrap();
    assert_eq!(device.class, 300);
    assert!(device.autocollimation_lamp());
    assert_eq!(info.firmware.unwrap().to_string(), "4.2.0");
    assert_eq!(info.geocom.unwrap().to_string(), "1.50.0");
    assert_eq!(info.double_precision, 15);
    // The record names the instrument in JSON for the run log.
    let json = serde_json::to_value(&info).unwrap();
    assert_eq!(json["name"], "TM30");
}

#[tokio::test(start_paused = true)]
async fn angles_follow_the_bench_truth_and_the_shafts() {
    // S1 autocollimates P +x, looking aft (circle zero 180°): Hz reads the INS heading ψ_I + β.
    let psi = as_to_rad(20.0);
    let truth = BenchTruth {
        xi_ins: [0.0, 0.0, psi],
        ..BenchTruth::default()
    };
    let shafts = ShaftState::default();
    let cfg = TheodoliteConfig {
        errors: InstrumentErrors {
            circle_zero: PI,
            ..InstrumentErrors::default()
        },
        ..TheodoliteConfig::default()
    };
    let sim = SimTheodolite::new(cfg, shafts.clone());
    sim.set_target(Some(Sighting::autocollimation(truth, Mirror::PPlusX)));
    let (a, b) = tokio::io::duplex(4096);
    tokio::spawn(serve(b, sim));
    let mut c = Client::connect(a, opts()).await.unwrap();

    let r = c.angle_complete(InclineMode::Measure).await.unwrap();
    assert!(r.warning.is_none());
    assert_eq!(r.value.face, Face::I);
    assert!(
        rad_to_as(wrap_pi(r.value.hz - psi)).abs() < 3.0,
        "{}",
        rad_to_as(r.value.hz)
    );
    assert!(rad_to_as(r.value.v - FRAC_PI_2).abs() < 3.0);

    // Turning the INS shaft turns the mirror, and the reading follows it.
    let beta = as_to_rad(300.0);
    shafts.set(ShaftId::InsAzimuth, beta);
    let r = c.angles(InclineMode::Measure).await.unwrap();
    assert!(rad_to_as(wrap_pi(r.value.hz - psi - beta)).abs() < 3.0);
}

#[tokio::test(start_paused = true)]
async fn motorized_two_face_reduction_recovers_the_instrument_errors() {
    let (c_err, a_err, i_err) = (as_to_rad(15.0), as_to_rad(-10.0), as_to_rad(8.0));
    let cfg = TheodoliteConfig {
        errors: InstrumentErrors {
            collimation: c_err,
            tilt_axis: a_err,
            vertical_index: i_err,
            sigma: 0.0,
            ..InstrumentErrors::default()
        },
        ..TheodoliteConfig::default()
    };
    let (mut c, sim, _server) = start(cfg, opts()).await;
    let d = Vector3::new(1.0f64, 0.2, -0.05).normalize();
    let z = (-d.z).acos();
    let t0 = Instant::now();
    let pair = c
        .measure_two_face(InclineMode::Measure, &mut NoOperator)
        .await
        .unwrap();
    // The transit took simulated motor time (180° at 45°/s plus settling), not real time.
    assert!(Instant::now() - t0 >= Duration::from_secs(4));
    assert_eq!(sim.face(), SimFace::II);
    assert_eq!(pair.face_one.face, Face::I);
    assert_eq!(pair.face_two.face, Face::II);
    let expect_ca = c_err / z.sin() + a_err * z.cos() / z.sin();
    assert!(rad_to_as(pair.collimation_term() - expect_ca).abs() < 0.01);
    assert!(rad_to_as(pair.index() - i_err).abs() < 0.01);
    assert!(rad_to_as(wrap_pi(pair.hz() - d.y.atan2(d.x))).abs() < 0.01);
    assert!(rad_to_as(pair.zenith() - z).abs() < 0.01);
}

#[tokio::test(start_paused = true)]
async fn non_motorized_two_face_asks_the_operator() {
    let cfg = TheodoliteConfig {
        motorized: false,
        ..TheodoliteConfig::default()
    };
    let (mut c, sim, _server) = start(cfg, opts()).await;
    // Without an operator the face change is a typed error, not a hang.
    let err = c
        .measure_two_face(InclineMode::Measure, &mut NoOperator)
        .await
        .unwrap_err();
    assert!(matches!(err, Error::Operator(_)), "{err}");
    let mut op = SimOperator(sim.clone(), 0);
    let pair = c
        .measure_two_face(InclineMode::Measure, &mut op)
        .await
        .unwrap();
    assert_eq!(op.1, 1);
    assert_eq!(sim.face(), SimFace::II);
    assert!(rad_to_as(pair.index()).abs() < 5.0);
    // Positioning is refused by an instrument without motors.
    let err = c.position(0.0, FRAC_PI_2).await.unwrap_err();
    assert_eq!(err.instrument_code(), Some(grc::AUT_MOTOR_ERROR));
}

#[tokio::test(start_paused = true)]
async fn positioning_takes_simulated_time_and_can_time_out() {
    let cfg = TheodoliteConfig {
        slew_rate: 10f64.to_radians(),
        settle_time: 0.5,
        ..TheodoliteConfig::default()
    };
    let (mut c, sim, _server) = start(cfg, opts()).await;
    let (h0, _) = sim.with(|d| d.pointing());
    let t0 = Instant::now();
    c.position(h0 + 30f64.to_radians(), FRAC_PI_2)
        .await
        .unwrap();
    let dt = (Instant::now() - t0).as_secs_f64();
    assert!((3.4..3.7).contains(&dt), "{dt}");
    // 150° at 10°/s exceeds the 7 s AUT timeout: the instrument answers AUT_TIMEOUT.
    let err = c
        .position(h0 + 180f64.to_radians(), FRAC_PI_2)
        .await
        .unwrap_err();
    assert_eq!(err.instrument_code(), Some(grc::AUT_TIMEOUT));
}

#[tokio::test(start_paused = true)]
async fn compensator_off_gives_a_warning_with_data() {
    let (mut c, _sim, _server) = start(TheodoliteConfig::default(), opts()).await;
    c.call(&shaftcal::geocom::request::SetInclineSwitch(false))
        .await
        .unwrap();
    let r = c.angle_complete(InclineMode::Measure).await.unwrap();
    let w = r.warning.expect("warning");
    assert_eq!(w.code, grc::TMC_NO_FULL_CORRECTION);
    assert!(r.value.v > 1.0 && r.value.v < 2.0);
    let (log, _) = c.take_exchanges();
    assert_eq!(
        log.last().unwrap().outcome,
        AttemptOutcome::Warning {
            code: grc::TMC_NO_FULL_CORRECTION
        }
    );
}

async fn with_fault(fault: Fault) -> (Client<DuplexStream>, SimTheodolite, Server) {
    let (c, sim, server) = start(TheodoliteConfig::default(), opts()).await;
    sim.inject(ScheduledFault::on_rpc(2003, 1, fault));
    (c, sim, server)
}

#[tokio::test(start_paused = true)]
async fn no_reply_is_retried() {
    let (mut c, _sim, _server) = with_fault(Fault::NoReply).await;
    let _ = c.take_exchanges();
    let t0 = Instant::now();
    c.angle_complete(InclineMode::Measure).await.unwrap();
    assert!(Instant::now() - t0 >= Duration::from_secs(5));
    assert_eq!(
        outcomes(&mut c),
        vec![AttemptOutcome::Timeout, AttemptOutcome::Ok]
    );
}

#[tokio::test(start_paused = true)]
async fn garbage_split_and_partial_lines_are_absorbed() {
    for fault in [
        Fault::Garbage {
            len: 40,
            terminated: false,
        },
        Fault::Garbage {
            len: 3000,
            terminated: true,
        },
        Fault::Split {
            at: 7,
            gap: Duration::from_millis(300),
        },
    ] {
        let (mut c, _sim, _server) = with_fault(fault.clone()).await;
        let _ = c.take_exchanges();
        c.angle_complete(InclineMode::Measure).await.unwrap();
        assert_eq!(outcomes(&mut c), vec![AttemptOutcome::Ok], "{fault:?}");
    }
}

#[tokio::test(start_paused = true)]
async fn late_and_concatenated_replies_are_caught_by_the_transaction_id() {
    for fault in [
        Fault::Late {
            delay: Duration::from_secs(7),
        },
        Fault::Concatenate,
        Fault::WrongTrId,
    ] {
        let (mut c, _sim, _server) = with_fault(fault.clone()).await;
        let _ = c.take_exchanges();
        c.angle_complete(InclineMode::Measure).await.unwrap();
        let (log, _) = c.take_exchanges();
        let outcomes: Vec<_> = log.iter().map(|e| e.outcome.clone()).collect();
        assert_eq!(
            outcomes,
            vec![AttemptOutcome::Timeout, AttemptOutcome::Ok],
            "{fault:?}"
        );
        if fault != Fault::WrongTrId {
            // The stale reply of attempt 1 arrived during attempt 2 and was discarded there.
            let stale = format!("%R1P,0,{}:", log[0].trid);
            assert!(
                log[1].discarded.iter().any(|l| l.starts_with(&stale)),
                "{fault:?}: {:?}",
                log[1].discarded
            );
        }
    }
}

#[tokio::test(start_paused = true)]
async fn corrupt_crc_and_incomplete_replies_are_retried() {
    for (fault, first) in [
        (Fault::CorruptCrc, "framing"),
        (Fault::Incomplete, "decode"),
        (
            Fault::ComCode {
                code: grc::COM_SRVR_RX_CHECKSUM_ERROR,
            },
            "com",
        ),
        (
            Fault::ReturnCode {
                code: grc::TMC_ACCURACY_GUARANTEE,
            },
            "decode",
        ),
    ] {
        let (mut c, _sim, _server) = with_fault(fault.clone()).await;
        let _ = c.take_exchanges();
        c.angle_complete(InclineMode::Measure).await.unwrap();
        let got = outcomes(&mut c);
        assert_eq!(got.len(), 2, "{fault:?}: {got:?}");
        let kind = match &got[0] {
            AttemptOutcome::Framing { .. } => "framing",
            AttemptOutcome::Decode { .. } => "decode",
            AttemptOutcome::ComError { .. } => "com",
            other => panic!("{fault:?}: {other:?}"),
        };
        assert_eq!(kind, first, "{fault:?}");
        assert_eq!(got[1], AttemptOutcome::Ok);
    }
}

#[tokio::test(start_paused = true)]
async fn hard_errors_are_typed_and_not_retried() {
    let (mut c, _sim, _server) = with_fault(Fault::ReturnCode {
        code: grc::TMC_ANGLE_ERROR,
    })
    .await;
    let _ = c.take_exchanges();
    let err = c.angle_complete(InclineMode::Measure).await.unwrap_err();
    assert!(
        matches!(err, Error::Instrument(ref e) if e.code == grc::TMC_ANGLE_ERROR),
        "{err}"
    );
    assert_eq!(outcomes(&mut c).len(), 1);
    // A communication error that is not transient is a link error, at once.
    let (mut c, _sim, _server) = with_fault(Fault::ComCode {
        code: grc::COM_NO_CHECKSUM,
    })
    .await;
    let err = c.angle_complete(InclineMode::Measure).await.unwrap_err();
    assert!(
        matches!(
            err,
            Error::Link(LinkError::Com {
                code: grc::COM_NO_CHECKSUM,
                ..
            })
        ),
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn persistent_faults_end_in_typed_link_errors() {
    let (mut c, sim, _server) = start(TheodoliteConfig::default(), opts()).await;
    sim.inject(ScheduledFault {
        trigger: Trigger::EveryRpc { rpc: 2003 },
        fault: Fault::NoReply,
    });
    let t0 = Instant::now();
    let err = c.angle_complete(InclineMode::Measure).await.unwrap_err();
    assert!(
        matches!(
            err,
            Error::Link(LinkError::Timeout {
                rpc: 2003,
                attempts: 3,
                ..
            })
        ),
        "{err}"
    );
    let waited = Instant::now() - t0;
    assert!(waited >= Duration::from_secs(15) && waited < Duration::from_millis(15_100));

    let (mut c, sim, _server) = start(TheodoliteConfig::default(), opts()).await;
    sim.inject(ScheduledFault {
        trigger: Trigger::EveryRpc { rpc: 2107 },
        fault: Fault::WrongTrId,
    });
    let err = c.angles(InclineMode::Measure).await.unwrap_err();
    assert!(
        matches!(err, Error::Link(LinkError::TransactionMismatch { .. })),
        "{err}"
    );
    // The client is still usable for other RPCs afterwards.
    assert_eq!(c.face().await.unwrap(), Face::I);
}

#[tokio::test(start_paused = true)]
async fn disconnect_is_a_closed_link() {
    let (mut c, _sim, server) = with_fault(Fault::Disconnect).await;
    let err = c.angle_complete(InclineMode::Measure).await.unwrap_err();
    assert!(matches!(err, Error::Link(LinkError::Closed)), "{err}");
    assert_eq!(server.await.unwrap().unwrap(), ServeEnd::Disconnected);
}

#[tokio::test(start_paused = true)]
async fn face_change_without_reply_is_verified_not_repeated() {
    // AUT_ChangeFace toggles, so a lost reply must not cause a second transit.
    let (mut c, sim, _server) = start(TheodoliteConfig::default(), opts()).await;
    sim.inject(ScheduledFault::on_rpc(9028, 1, Fault::NoReply));
    let pair = c
        .measure_two_face(InclineMode::Measure, &mut NoOperator)
        .await
        .unwrap();
    assert_eq!(pair.face_two.face, Face::II);
    assert_eq!(sim.face(), SimFace::II);
    let (log, _) = c.take_exchanges();
    let transits = log.iter().filter(|e| e.rpc == 9028).count();
    assert_eq!(transits, 1);
}

#[tokio::test(start_paused = true)]
async fn crc_on_both_sides_and_refused_crc() {
    let copts = ClientOptions {
        crc: true,
        ..opts()
    };
    let (mut c, _sim, _server) = start(TheodoliteConfig::default(), copts.clone()).await;
    c.angle_complete(InclineMode::Measure).await.unwrap();
    let (log, _) = c.take_exchanges();
    let last = log.last().unwrap();
    assert!(last.request.starts_with("%R1Q,2003,") && last.request.matches(',').count() >= 3);
    assert!(
        last.reply
            .as_ref()
            .unwrap()
            .split(':')
            .next()
            .unwrap()
            .matches(',')
            .count()
            == 3
    );

    let cfg = TheodoliteConfig {
        crc_supported: false,
        ..TheodoliteConfig::default()
    };
    let (a, b) = tokio::io::duplex(4096);
    tokio::spawn(serve(b, SimTheodolite::new(cfg, ShaftState::default())));
    let err = Client::connect(a, copts).await.unwrap_err();
    assert!(
        matches!(
            err,
            Error::Link(LinkError::Com {
                code: grc::COM_NO_CHECKSUM,
                ..
            })
        ),
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn unknown_rpc_is_an_instrument_error() {
    let (mut c, _sim, _server) = start(TheodoliteConfig::default(), opts()).await;
    let err = c
        .call_raw(2019, vec![], Duration::from_secs(1), true)
        .await
        .unwrap_err();
    assert_eq!(err.instrument_code(), Some(grc::COM_PROC_UNAVAIL));
}

/// A scripted instrument: for each request line, the reply to send (with `{t}` replaced by the
/// request's transaction id), or `None` to stay silent.
async fn scripted(io: DuplexStream, script: Vec<Option<&'static str>>) -> Vec<String> {
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
    let (rd, mut wr) = tokio::io::split(io);
    let mut rd = BufReader::new(rd);
    let mut seen = Vec::new();
    for step in script {
        let mut line = String::new();
        loop {
            line.clear();
            if rd.read_line(&mut line).await.unwrap() == 0 {
                return seen;
            }
            if !line.trim().is_empty() {
                break;
            }
        }
        let req = line.trim().to_string();
        let trid = req.split([',', ':']).nth(2).unwrap_or("0").to_string();
        seen.push(req);
        if let Some(reply) = step {
            wr.write_all(reply.replace("{t}", &trid).as_bytes())
                .await
                .unwrap();
        }
    }
    seen
}

#[tokio::test(start_paused = true)]
async fn an_unreadable_request_is_retried_at_once() {
    let (a, b) = tokio::io::duplex(4096);
    let peer = tokio::spawn(scripted(
        b,
        vec![Some("%R1P,3080,0:0\r\n"), Some("%R1P,0,{t}:0,\"TM30\"\r\n")],
    ));
    let mut c = Client::new(a, opts());
    let t0 = Instant::now();
    let name = c
        .call(&shaftcal::geocom::request::GetInstrumentName)
        .await
        .unwrap();
    assert_eq!(name.value, "TM30");
    // No timeout was waited out: the 3080 reply with TrId 0 was taken as ours.
    assert_eq!(Instant::now(), t0);
    let seen = peer.await.unwrap();
    assert_eq!(seen, ["%R1Q,5004,1:", "%R1Q,5004,2:"]);
    assert_eq!(
        outcomes(&mut c),
        vec![
            AttemptOutcome::ComError {
                code: grc::COM_CANT_DECODE_REQ
            },
            AttemptOutcome::Ok
        ]
    );
}

#[tokio::test(start_paused = true)]
async fn transaction_ids_wrap_before_they_overflow() {
    let (a, b) = tokio::io::duplex(1 << 16);
    let script = vec![Some("%R1P,0,{t}:0\r\n"); 32_769];
    let peer = tokio::spawn(scripted(b, script));
    let mut c = Client::new(a, opts());
    for _ in 0..32_769 {
        c.call(&shaftcal::geocom::request::NullProc).await.unwrap();
    }
    let (log, _) = c.take_exchanges();
    assert_eq!(log.last().unwrap().trid, 2);
    assert!(log.iter().all(|e| (1..=32767).contains(&e.trid)));
    drop(c);
    assert_eq!(peer.await.unwrap().len(), 32_769);
}

#[test]
fn theodolite_config_reads_from_toml() {
    let cfg: TheodoliteConfig = toml::from_str(
        r#"
        motorized = false
        crc_supported = false
        wire_baud = 115200
        seed = 42

        [identity]
        name = "TDA5005"
        serial = 1234
        device_class = 8

        [errors]
        collimation = 2.4e-5
        sigma = 2.4e-6

        [sighting]
        kind = "autocollimation"
        mirror = "c1_plus_y"

        [truth]
        pitch = [1e-5, -2e-5]

        [[faults]]
        on = "rpc"
        rpc = 2003
        n = 2
        fault = { kind = "late", delay = 7.5 }

        [[faults]]
        on = "every_rpc"
        rpc = 9027
        fault = { kind = "return_code", code = 8704 }
        "#,
    )
    .unwrap();
    assert!(!cfg.motorized && !cfg.crc_supported);
    assert_eq!(cfg.wire_baud, Some(115_200));
    assert_eq!(cfg.identity.name, "TDA5005");
    assert_eq!(cfg.identity.geocom, [1, 50, 0]);
    assert_eq!(cfg.errors.collimation, 2.4e-5);
    assert_eq!(cfg.truth.pitch, [1e-5, -2e-5]);
    assert_eq!(
        cfg.faults[0],
        ScheduledFault::on_rpc(
            2003,
            2,
            Fault::Late {
                delay: Duration::from_millis(7500)
            }
        )
    );
    assert_eq!(cfg.faults[1].trigger, Trigger::EveryRpc { rpc: 9027 });
}
