//! `shaftcal probe`: read each node's identity, device type and state.

use std::time::Duration;

use super::NodeId;
use super::cia402::{self, obj};
use super::master::{Master, MasterConfig};
use super::nmt::NmtState;
use super::sdo::Address;
use crate::can::CanBus;

/// Identity object 0x1018.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Identity {
    /// 0x1018:01 vendor ID.
    pub vendor_id: u32,
    /// 0x1018:02 product code.
    pub product_code: u32,
    /// 0x1018:03 revision number.
    pub revision: u32,
    /// 0x1018:04 serial number.
    pub serial: u32,
}

/// What `probe` found out about one node.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct NodeReport {
    /// Node ID.
    pub node_id: NodeId,
    /// 0x1000 device type (0x00020192: CiA 402 servo).
    pub device_type: Option<u32>,
    /// 0x1018.
    pub identity: Option<Identity>,
    /// 0x1008 manufacturer device name.
    pub device_name: Option<String>,
    /// NMT state from the last heartbeat.
    pub nmt_state: Option<NmtState>,
    /// 0x6041 statusword.
    pub statusword: Option<u16>,
    /// CiA 402 state decoded from the statusword.
    pub cia402_state: Option<cia402::State>,
    /// The first error met, if the node did not answer fully.
    pub error: Option<String>,
}

/// Read identity and state of `node` over a running master. `heartbeat_wait` bounds the wait
/// for a heartbeat (to learn the NMT state).
pub async fn probe_node(master: &Master, node: NodeId, heartbeat_wait: Duration) -> NodeReport {
    let mut health = master.health(node);
    let mut r = NodeReport {
        node_id: node,
        device_type: None,
        identity: None,
        device_name: None,
        nmt_state: None,
        statusword: None,
        cia402_state: None,
        error: None,
    };
    let fail = |r: &mut NodeReport, e: super::master::SdoError| {
        if r.error.is_none() {
            r.error = Some(e.to_string());
        }
    };
    match master
        .read_u32(node, Address::new(obj::DEVICE_TYPE, 0))
        .await
    {
        Ok(v) => r.device_type = Some(v),
        Err(e) => fail(&mut r, e),
    }
    if r.device_type.is_some() {
        let mut id = [0u32; 4];
        let mut ok = true;
        for (i, v) in id.iter_mut().enumerate() {
            match master
                .read_u32(node, Address::new(obj::IDENTITY, i as u8 + 1))
                .await
            {
                Ok(x) => *v = x,
                Err(e) => {
                    ok = false;
                    fail(&mut r, e);
                    break;
                }
            }
        }
        if ok {
            r.identity = Some(Identity {
                vendor_id: id[0],
                product_code: id[1],
                revision: id[2],
                serial: id[3],
            });
        }
        match master
            .read_string(node, Address::new(obj::DEVICE_NAME, 0))
            .await
        {
            Ok(s) => r.device_name = Some(s),
            Err(e) => fail(&mut r, e),
        }
        match master
            .read_u16(node, Address::new(obj::STATUSWORD, 0))
            .await
        {
            Ok(s) => {
                r.statusword = Some(s);
                r.cia402_state = cia402::State::decode(s);
            }
            Err(e) => fail(&mut r, e),
        }
    }
    let _ = tokio::time::timeout(
        heartbeat_wait,
        health.wait_for(|h| h.nmt.is_some_and(|s| s != NmtState::BootUp)),
    )
    .await;
    r.nmt_state = health.borrow().nmt;
    r
}

/// Probe one drive: its heartbeat period (0x1017) first, then identity and state, waiting for a
/// heartbeat 1.5 periods (and a margin). A drive that answers no SDO or sends no heartbeat is an
/// error, with what to check.
pub async fn probe_drive(
    master: &Master,
    node: NodeId,
    consumer_timeout_ms: u64,
) -> (NodeReport, Option<String>) {
    master.register(node);
    let period = master
        .read_u16(node, Address::new(obj::HEARTBEAT_TIME, 0))
        .await;
    let wait_ms = match &period {
        Ok(p) if *p > 0 => u64::from(*p) * 3 / 2 + 50,
        _ => consumer_timeout_ms.max(500),
    };
    let report = probe_node(master, node, Duration::from_millis(wait_ms)).await;
    let error = match (&period, report.nmt_state) {
        (Err(e), _) => Some(format!(
            "node {node} does not answer ({e}): check its power, node id, the bitrate and the bus termination"
        )),
        (Ok(0), _) => Some(format!(
            "node {node}: its heartbeat producer is off (0x1017 = 0): a lost link could not be detected; set 0x1017 or let `shaftcal run` write it"
        )),
        (Ok(_), None | Some(NmtState::BootUp)) => Some(format!(
            "node {node}: no heartbeat within {wait_ms} ms (0x1017 = {} ms): check the drive's heartbeat producer and the bus",
            period.as_ref().map_or(0, |p| *p)
        )),
        _ => report.error.clone(),
    };
    (report, error)
}

/// Start a master on `bus`, probe `nodes` one after the other, stop the master.
pub async fn probe<B: CanBus>(bus: B, nodes: &[NodeId], config: MasterConfig) -> Vec<NodeReport> {
    let (master, tasks) = Master::start(bus, config);
    for &n in nodes {
        master.register(n);
    }
    let mut out = Vec::with_capacity(nodes.len());
    for &n in nodes {
        out.push(probe_node(&master, n, Duration::from_millis(500)).await);
    }
    tasks.shutdown().await;
    out
}
