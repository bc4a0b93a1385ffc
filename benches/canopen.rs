//! SDO expedited round trips per second against the simulated drive, over the in-memory bus
//! and over SLCAN on a pseudo-terminal. A 1 Mbit/s bus carries about 4000 per second (two
//! 8-byte frames of ~125 bits each per round trip).

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use shaftcal::can::mem::MemBus;
use shaftcal::can::slcan::{Bitrate, SlcanBus};
use shaftcal::can::{CanBus, CanId, CanRx, CanTx, Frame};
use shaftcal::canopen::NodeId;
use shaftcal::canopen::master::{Master, MasterConfig};
use shaftcal::canopen::sdo::Address;
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::{BusConfig, CanFrame, spawn_drives};

fn attach(bus: &MemBus) {
    let mut cfg = BusConfig::bench(1.0);
    cfg.drives.retain(|d| d.node_id == 3);
    let (mut link, _control, _task) = spawn_drives(cfg, ShaftState::default());
    let (mut tx, mut rx) = bus.port().split();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                Ok(f) = rx.recv() => {
                    let mut data = [0u8; 8];
                    data[..f.data().len()].copy_from_slice(f.data());
                    let s = CanFrame { id: f.id().raw(), extended: false, rtr: false, len: f.dlc(), data };
                    if link.to_drives.send(s).await.is_err() { return; }
                }
                Some(f) = link.from_drives.recv() => {
                    let id = CanId::standard(f.id as u16).expect("standard id");
                    let _ = tx.send(Frame::new(id, f.data()).expect("frame")).await;
                }
                else => return,
            }
        }
    });
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let node = NodeId::new(3).expect("node");
    let sw = Address::new(0x6041, 0);
    let mut g = c.benchmark_group("sdo_expedited_upload");
    g.throughput(Throughput::Elements(1));
    g.measurement_time(Duration::from_secs(3));

    let mem_master = rt.block_on(async {
        let bus = MemBus::default();
        attach(&bus);
        Master::start(bus.port(), MasterConfig::default()).0
    });
    g.bench_function("in_memory", |b| {
        b.iter(|| rt.block_on(mem_master.read_u16(node, sw)).expect("sdo"))
    });

    let (pty_master, _handle) = rt.block_on(async {
        let mut cfg = BusConfig::bench(1.0);
        cfg.drives.retain(|d| d.node_id == 3);
        let (path, handle) =
            shaftcal_sim::slcan::serve_pty(cfg, ShaftState::default()).expect("pty");
        let bus = SlcanBus::open_serial(path.to_str().expect("utf-8 path"), Bitrate::M1)
            .await
            .expect("open");
        (Master::start(bus, MasterConfig::default()).0, handle)
    });
    g.bench_function("slcan_pty", |b| {
        b.iter(|| rt.block_on(pty_master.read_u16(node, sw)).expect("sdo"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
