//! Shared harness for the CAN integration tests: the simulated drives (shaftcal-sim, written
//! from the spec) on the root crate's in-memory bus, and test gimbal configurations.

#![allow(dead_code)]

use shaftcal::can::mem::MemBus;
use shaftcal::can::{CanBus, CanId, CanRx, CanTx, Frame};
use shaftcal::gimbal::{AxisConfig, GimbalConfig};
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::{BusConfig, CanFrame, DriveControl, spawn_drives};

fn to_sim(f: &Frame) -> CanFrame {
    let mut data = [0u8; 8];
    data[..f.data().len()].copy_from_slice(f.data());
    CanFrame {
        id: f.id().raw(),
        extended: f.id().is_extended(),
        rtr: f.is_remote(),
        len: f.dlc(),
        data,
    }
}

fn from_sim(f: &CanFrame) -> Option<Frame> {
    let id = if f.extended {
        CanId::extended(f.id)?
    } else {
        CanId::standard(u16::try_from(f.id).ok()?)?
    };
    if f.rtr {
        Frame::remote(id, f.len)
    } else {
        Frame::new(id, f.data())
    }
}

/// Attach the simulated drives of `config` to `bus` (a bridge task converts frame types).
pub fn attach_drives(bus: &MemBus, config: BusConfig, shafts: ShaftState) -> DriveControl {
    let (mut link, control, _task) = spawn_drives(config, shafts);
    let (mut tx, mut rx) = bus.port().split();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                f = rx.recv() => match f {
                    Ok(f) => {
                        if link.to_drives.send(to_sim(&f)).await.is_err() {
                            return;
                        }
                    }
                    Err(e) if e.is_fatal() => return,
                    Err(e) => panic!("in-memory bus: {e}"),
                },
                f = link.from_drives.recv() => match f {
                    Some(f) => {
                        let f = from_sim(&f).expect("drives send valid frames");
                        tx.send(f).await.expect("in-memory send");
                    }
                    None => return,
                },
            }
        }
    });
    control
}

/// Fast profiles so sweeps take little (virtual or real) time.
pub fn fast(mut a: AxisConfig) -> AxisConfig {
    a.velocity_dps = 90.0;
    a.acceleration_dps2 = 360.0;
    a
}

/// The bench gimbal with fast profiles.
pub fn gimbal_config() -> GimbalConfig {
    GimbalConfig {
        ins_azimuth: fast(AxisConfig::ins_azimuth()),
        star_azimuth: fast(AxisConfig::star_azimuth()),
        star_pitch: fast(AxisConfig::star_pitch()),
        park_deg: [0.0; 3],
    }
}

/// Degrees of a true shaft angle.
pub fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

/// One encoder count at 2^20 counts per revolution, in degrees.
pub const COUNT_DEG: f64 = 360.0 / 1_048_576.0;
