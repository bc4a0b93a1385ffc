//! The live view, checked with a client written against the Foxglove WebSocket protocol
//! specification (subprotocol `foxglove.sdk.v1`, formerly `foxglove.websocket.v1`; the client
//! offers both, as Lichtblick does, and the SDK's server picks the new name), not the SDK: a client
//! joining mid-run reads `serverInfo` and `advertise`, subscribes, and decodes the binary
//! `messageData` frames (opcode 0x01, subscription id u32 LE, log time u64 LE, payload). Every
//! channel of the recording is advertised with its JSON Schema, and a message logged after the
//! subscription arrives on each, the same bytes as in the file.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::time::Duration;

use futures::{SinkExt as _, StreamExt as _};
use serde_json::{Value, json};
use shaftcal::record::live::LiveView;
use shaftcal::record::messages::{
    AxisStatus, CanFrame, Direction, FrameTransform, LogLevel, LogLine, Outcome,
};
use shaftcal::record::metadata::RunResult;
use shaftcal::record::{Recorder, RecorderOptions};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(addr: SocketAddr) -> Ws {
    let mut request = format!("ws://{addr}").into_client_request().unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1, foxglove.sdk.v1".parse().unwrap(),
    );
    let (ws, response) = tokio_tungstenite::connect_async(request).await.unwrap();
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1"
    );
    ws
}

async fn next(ws: &mut Ws) -> Message {
    tokio::time::timeout(Duration::from_secs(10), ws.next())
        .await
        .expect("the server answers within 10 s")
        .expect("the connection stays open")
        .unwrap()
}

fn axis_status() -> AxisStatus {
    AxisStatus {
        axis: "star_pitch".into(),
        actual_deg: 40.0,
        target_deg: Some(40.0),
        velocity_deg_s: None,
        statusword: 0x1637,
        state: "operation_enabled".into(),
        target_reached: true,
        fault: false,
        warning: false,
        internal_limit: false,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_joining_mid_run_sees_the_channels_and_their_messages() {
    let live = LiveView::start("127.0.0.1:0".parse().unwrap(), "shaftcal test")
        .await
        .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("live.mcap");
    let rec = Recorder::create(
        &path,
        RecorderOptions {
            live: Some(live.clone()),
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    let status = rec.channel::<AxisStatus>().unwrap();
    let tf = rec.channel::<FrameTransform>().unwrap();
    let log = rec.channel::<LogLine>().unwrap();
    // Before anyone listens: in the file only.
    can.log(&CanFrame::data(
        "can0",
        Direction::Tx,
        0x601,
        false,
        &[0x40],
    ))
    .unwrap();

    let mut ws = connect(live.local_addr()).await;
    let mut server_info = None;
    let mut channels: BTreeMap<String, Value> = BTreeMap::new();
    while server_info.is_none() || channels.len() < 4 {
        match next(&mut ws).await {
            Message::Text(text) => {
                let msg: Value = serde_json::from_str(text.as_str()).unwrap();
                match msg["op"].as_str() {
                    Some("serverInfo") => server_info = Some(msg),
                    Some("advertise") => {
                        for c in msg["channels"].as_array().unwrap() {
                            channels.insert(c["topic"].as_str().unwrap().to_owned(), c.clone());
                        }
                    }
                    _ => {}
                }
            }
            other => panic!("unexpected before subscribing: {other:?}"),
        }
    }
    assert_eq!(server_info.unwrap()["name"], "shaftcal test");
    let expected = [
        ("/can/frames", "shaftcal.CanFrame"),
        ("/axis/status", "shaftcal.AxisStatus"),
        ("/gimbal/tf", "foxglove.FrameTransform"),
        ("/log", "foxglove.Log"),
    ];
    for (topic, schema_name) in expected {
        let c = &channels[topic];
        assert_eq!(c["encoding"], "json", "{topic}");
        assert_eq!(c["schemaName"], schema_name, "{topic}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{topic}");
        let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["title"], schema_name, "{topic}");
    }

    // Subscribe to every channel: subscription id k+1 for the k-th topic.
    let subscriptions: Vec<Value> = expected
        .iter()
        .enumerate()
        .map(|(k, (topic, _))| json!({"id": k + 1, "channelId": channels[*topic]["id"]}))
        .collect();
    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": subscriptions}).to_string(),
    ))
    .await
    .unwrap();

    // Log until one message of each channel has come through (the subscription takes effect
    // asynchronously on the server).
    let mut received: BTreeMap<u32, (u64, Value)> = BTreeMap::new();
    let mut rounds = 0;
    while received.len() < expected.len() {
        rounds += 1;
        assert!(
            rounds < 200,
            "only {} of the channels arrived",
            received.len()
        );
        can.log(&CanFrame::data(
            "can0",
            Direction::Rx,
            0x581,
            false,
            &[0x4b, 0x41, 0x60],
        ))
        .unwrap();
        status.log(&axis_status()).unwrap();
        tf.log(&FrameTransform::shaft("star_pitch", 40.0, false).unwrap())
            .unwrap();
        log.log(&LogLine::new(LogLevel::Info, "shaftcal::test", "hello"))
            .unwrap();
        let deadline = tokio::time::Instant::now() + Duration::from_millis(50);
        while let Ok(Some(msg)) = tokio::time::timeout_at(deadline, ws.next()).await {
            if let Message::Binary(data) = msg.unwrap() {
                assert_eq!(data[0], 0x01, "messageData opcode");
                let sub = u32::from_le_bytes(data[1..5].try_into().unwrap());
                let log_time = u64::from_le_bytes(data[5..13].try_into().unwrap());
                let payload: Value = serde_json::from_slice(&data[13..]).unwrap();
                received.entry(sub).or_insert((log_time, payload));
            }
        }
    }
    for (k, (topic, _)) in expected.iter().enumerate() {
        let (log_time, payload) = &received[&(k as u32 + 1)];
        let schema: Value =
            serde_json::from_str(channels[*topic]["schema"].as_str().unwrap()).unwrap();
        let validator = jsonschema::validator_for(&schema).unwrap();
        assert!(validator.is_valid(payload), "{topic}: {payload}");
        assert!(
            *log_time > 1_600_000_000_000_000_000,
            "{topic}: log time {log_time}"
        );
    }
    assert_eq!(received[&2].1["state"], "operation_enabled");
    assert_eq!(received[&3].1["child_frame_id"], "star_pitch");
    assert_eq!(received[&4].1["message"], "hello");
    assert_eq!(received[&1].1["id"], 0x581);

    // The same bytes in the file.
    rec.finish(&RunResult {
        outcome: Outcome::Pass,
        kind: shaftcal::record::messages::StopKind::Completed,
        reason: None,
        steps_passed: 0,
        steps_failed: 0,
    })
    .unwrap();
    let in_file = shaftcal::record::read_messages(&path, "/axis/status").unwrap();
    assert!(in_file.iter().any(|m| m.payload == received[&2].1));
    // Finishing the recording unadvertises its channels.
    let mut unadvertised = 0;
    while unadvertised < expected.len() {
        if let Message::Text(text) = next(&mut ws).await {
            let msg: Value = serde_json::from_str(text.as_str()).unwrap();
            if msg["op"] == "unadvertise" {
                unadvertised += msg["channelIds"].as_array().unwrap().len();
            }
        }
    }
}
