//! Value checks of the bench configuration: every number finite and in a physical range,
//! consistent with the others (limits the encoder counts can express, steps that give a sane
//! number of positions, timeouts against the heartbeat period), and the whole motion plan inside
//! the configured limits. Called from [`BenchConfig::validate`] before anything opens.
//!
//! Each check returns the dotted key of the offending value and what to do; the loader turns
//! the key into file:line:column.

use serde::{Deserialize, Deserializer};

use super::{AxisConfig, BenchConfig, CanTransport};

/// A failed check: the dotted key and what to do.
pub type Failure = (String, String);

/// The longest a single move may take at the configured profile, seconds: a slower axis is a
/// typo, and a move that cannot end in this time would hang the run.
pub const MAX_MOVE_S: f64 = 3600.0;
/// The most positions a sweep may have.
pub const MAX_SWEEP_POSITIONS: usize = 1000;
/// The producer heartbeat period the drives are given at connect, ms (0x1017).
pub fn heartbeat_period_ms() -> u64 {
    u64::from(crate::gimbal::AxisConfig::ins_azimuth().heartbeat_ms)
}

/// Deserialise exactly `N` numbers (TOML would otherwise ignore the surplus of a fixed array).
pub fn exact<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    let len = v.len();
    v.try_into().map_err(|_| {
        serde::de::Error::invalid_length(len, &format!("exactly {N} numbers").as_str())
    })
}

fn fail<T>(key: impl Into<String>, message: impl Into<String>) -> Result<T, Failure> {
    Err((key.into(), message.into()))
}

/// `v` finite and within `lo..=hi`.
fn range(key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), Failure> {
    if !v.is_finite() {
        return fail(
            key,
            format!("{v} is not a number: give {what} in {lo} … {hi}"),
        );
    }
    if v < lo || v > hi {
        return fail(key, format!("{v} is outside {lo} … {hi}: give {what}"));
    }
    Ok(())
}

/// `v` within `lo..=hi` (integers).
fn int_range(key: &str, v: u64, lo: u64, hi: u64, what: &str) -> Result<(), Failure> {
    if v < lo || v > hi {
        return fail(key, format!("{v} is outside {lo} … {hi}: give {what}"));
    }
    Ok(())
}

/// Checks of single values that must hold before the consistency checks make sense.
pub fn values(cfg: &BenchConfig) -> Result<(), Failure> {
    for (name, t) in &cfg.theodolites {
        let k = |f: &str| format!("theodolites.{name}.{f}");
        int_range(
            &k("timeout_ms"),
            t.timeout_ms,
            50,
            60_000,
            "the RPC timeout in ms (3000 is usual)",
        )?;
        int_range(
            &k("positioning_timeout_ms"),
            t.positioning_timeout_ms,
            t.timeout_ms.max(1000),
            600_000,
            "the positioning timeout in ms, at least timeout_ms (30000 is usual)",
        )?;
        int_range(
            &k("retries"),
            u64::from(t.retries),
            0,
            10,
            "the number of retries after a timeout",
        )?;
        if let Some(port) = &t.port {
            crate::geocom::Address::parse(port).or_else(|e| fail(k("port"), e.to_string()))?;
        }
    }
    let c = &cfg.can;
    match c.transport {
        // An SLCAN adapter has the nine rates of its `S0`…`S8` commands.
        CanTransport::Slcan if crate::can::slcan::Bitrate::from_bps(c.bitrate).is_none() => {
            return fail(
                "can.bitrate",
                format!(
                    "{} bit/s is not a rate an SLCAN adapter can be set to: use one of {} (the drives' rate)",
                    c.bitrate,
                    crate::can::slcan::Bitrate::list()
                ),
            );
        }
        // A SocketCAN interface runs at whatever `ip link` set; the run reads it at connect and
        // refuses a mismatch. Here only what CAN (ISO 11898) can be: 5 kbit/s … 1 Mbit/s.
        CanTransport::Socketcan => int_range(
            "can.bitrate",
            u64::from(c.bitrate),
            5_000,
            1_000_000,
            "the CAN bit rate in bit/s (the drives' rate, as `ip link` sets the interface)",
        )?,
        CanTransport::Slcan => {}
    }
    let hb = heartbeat_period_ms();
    int_range(
        "can.heartbeat_timeout_ms",
        c.heartbeat_timeout_ms,
        2 * hb,
        10_000,
        &format!(
            "the heartbeat consumer timeout in ms: at least twice the drives' heartbeat period of {hb} ms, at most 10 s (a lost drive must stop the motion quickly)"
        ),
    )?;
    int_range(
        "can.sdo_timeout_ms",
        c.sdo_timeout_ms,
        10,
        10_000,
        "the SDO timeout in ms (500 is usual)",
    )?;
    for (name, a) in cfg.axes.iter() {
        axis(name, a)?;
    }
    plan_values(cfg)?;
    fixtures(cfg)?;
    if let Some(s) = &cfg.sim {
        range(
            "sim.time_scale",
            s.time_scale,
            1.0,
            1000.0,
            "how many times faster than real time the simulation runs",
        )?;
        range(
            "sim.noise_as",
            s.noise_as,
            0.0,
            60.0,
            "the 1-sigma of a theodolite reading in arcsec",
        )?;
        range(
            "sim.operator_sigma_as",
            s.operator_sigma_as,
            0.0,
            600.0,
            "the 1-sigma of the operator's adjustment in arcsec",
        )?;
        let o = &s.operator;
        for (key, tasks) in [("repeat_at", &o.repeat_at), ("skip_at", &o.skip_at)] {
            for (i, &k) in tasks.iter().enumerate() {
                int_range(
                    &format!("sim.operator.{key}.{i}"),
                    u64::from(k),
                    1,
                    100_000,
                    "an operator task number as the prompts count them, from 1",
                )?;
            }
        }
        if let Some(i) = o.skip_at.iter().position(|k| o.repeat_at.contains(k)) {
            return fail(
                format!("sim.operator.skip_at.{i}"),
                format!(
                    "task {} is also in repeat_at: the simulated operator gives one answer per task",
                    o.skip_at[i]
                ),
            );
        }
        let t = &s.truth;
        for (key, v, hi) in [
            ("ins_misalignment_as", &t.ins_misalignment_as[..], 3600.0),
            ("eps_beta_as", &t.eps_beta_as[..], 600.0),
            ("eps_gamma_as", &t.eps_gamma_as[..], 600.0),
            ("eps_theta_as", &t.eps_theta_as[..], 600.0),
            ("calib", &t.calib[..2], 3600.0),
        ] {
            for (i, x) in v.iter().enumerate() {
                range(
                    &format!("sim.truth.{key}.{i}"),
                    *x,
                    -hi,
                    hi,
                    "a simulated error in arcsec",
                )?;
            }
        }
        range(
            "sim.truth.calib.2",
            t.calib[2],
            -180.0,
            180.0,
            "the simulated azimuth offset dH_z in degrees",
        )?;
        let i = &s.instrument;
        for (key, v) in [
            ("collimation_as", i.collimation_as),
            ("tilt_axis_as", i.tilt_axis_as),
            ("vertical_index_as", i.vertical_index_as),
            ("residual_tilt_as", i.residual_tilt_as),
        ] {
            range(
                &format!("sim.instrument.{key}"),
                v,
                0.0,
                600.0,
                "a 1-sigma instrument error in arcsec",
            )?;
        }
    }
    Ok(())
}

fn axis(name: &str, a: &AxisConfig) -> Result<(), Failure> {
    let k = |f: &str| format!("axes.{name}.{f}");
    int_range(
        &k("counts_per_rev"),
        u64::from(a.counts_per_rev),
        4,
        1 << 28,
        "the encoder counts per motor revolution",
    )?;
    range(
        &k("gear_ratio"),
        a.gear_ratio,
        1e-3,
        1e5,
        "motor revolutions per shaft revolution",
    )?;
    range(
        &k("min_deg"),
        a.min_deg,
        -1e5,
        1e5,
        "a shaft angle in degrees",
    )?;
    range(
        &k("max_deg"),
        a.max_deg,
        -1e5,
        1e5,
        "a shaft angle in degrees",
    )?;
    range(
        &k("park_deg"),
        a.park_deg,
        -1e5,
        1e5,
        "a shaft angle in degrees",
    )?;
    // Counts the drive sees: direction · angle · counts/° + zero offset, an INTEGER32.
    let per_deg = f64::from(a.counts_per_rev) * a.gear_ratio / 360.0;
    let i32_max = f64::from(i32::MAX);
    if a.zero_offset_counts.unsigned_abs() > i32::MAX as u64 {
        return fail(
            k("zero_offset_counts"),
            format!(
                "{} does not fit the drive's 32-bit position",
                a.zero_offset_counts
            ),
        );
    }
    for (f, deg) in [("min_deg", a.min_deg), ("max_deg", a.max_deg)] {
        let counts = f64::from(a.direction.signum()) * deg * per_deg + a.zero_offset_counts as f64;
        if counts.abs() > i32_max {
            return fail(
                k(f),
                format!(
                    "{deg}° is {counts:.0} counts at {} counts/rev × gear {}: the drive's position is a 32-bit count (±{}°); narrow the limit",
                    a.counts_per_rev,
                    a.gear_ratio,
                    ((i32_max - a.zero_offset_counts.unsigned_abs() as f64) / per_deg).floor()
                ),
            );
        }
    }
    range(
        &k("velocity_deg_s"),
        a.velocity_deg_s,
        1e-3,
        720.0,
        "the profile velocity in °/s",
    )?;
    range(
        &k("accel_deg_s2"),
        a.accel_deg_s2,
        1e-3,
        1e4,
        "the profile acceleration in °/s²",
    )?;
    for (f, v) in [
        ("velocity_deg_s", a.velocity_deg_s),
        ("accel_deg_s2", a.accel_deg_s2),
    ] {
        let c = v * per_deg;
        if c.round() < 1.0 || c > f64::from(u32::MAX) {
            return fail(
                k(f),
                format!(
                    "{v} is {c:.3} counts per second at this resolution: the drive takes 1 … {} counts",
                    u32::MAX
                ),
            );
        }
    }
    let span = (a.max_deg - a.min_deg).abs();
    let longest = span / a.velocity_deg_s + a.velocity_deg_s / a.accel_deg_s2;
    if longest > MAX_MOVE_S {
        return fail(
            k("velocity_deg_s"),
            format!(
                "a move across the limits would take {longest:.0} s at {} °/s: raise the velocity (a move must end within {MAX_MOVE_S} s)",
                a.velocity_deg_s
            ),
        );
    }
    range(
        &k("settle_window_as"),
        a.settle_window_as,
        1e-3,
        3600.0,
        "the settle window in arcsec",
    )?;
    int_range(
        &k("settle_dwell_ms"),
        a.settle_dwell_ms,
        0,
        60_000,
        "the settle dwell in ms (300 is usual)",
    )?;
    Ok(())
}

fn plan_values(cfg: &BenchConfig) -> Result<(), Failure> {
    let p = &cfg.plan;
    int_range(
        "plan.sets",
        u64::from(p.sets),
        1,
        50,
        "face pairs per sighting",
    )?;
    int_range(
        "plan.alignment_attempts",
        u64::from(p.alignment_attempts),
        1,
        20,
        "alignment attempts",
    )?;
    range(
        "plan.outlier_sigmas",
        p.outlier_sigmas,
        3.0,
        100.0,
        "the outlier rule in robust sigmas (5 is usual)",
    )?;
    range(
        "plan.azimuth_step_deg",
        p.azimuth_step_deg,
        1.0,
        60.0,
        "the azimuth step in degrees, dividing 360 (15 to 30 avoids aliasing)",
    )?;
    range(
        "plan.pitch_from_deg",
        p.pitch_from_deg,
        -89.0,
        89.0,
        "a pitch angle in degrees",
    )?;
    range(
        "plan.pitch_to_deg",
        p.pitch_to_deg,
        -89.0,
        89.0,
        "a pitch angle in degrees",
    )?;
    range(
        "plan.pitch_step_deg",
        p.pitch_step_deg,
        0.1,
        178.0,
        "the pitch step in degrees",
    )?;
    let n = (p.pitch_to_deg - p.pitch_from_deg).abs() / p.pitch_step_deg;
    if n < 2.0 - 1e-9 || n > MAX_SWEEP_POSITIONS as f64 {
        return fail(
            "plan.pitch_step_deg",
            format!(
                "{}° divides {} … {}° into {n:.1} steps: choose a step giving 2 … {MAX_SWEEP_POSITIONS} steps",
                p.pitch_step_deg, p.pitch_from_deg, p.pitch_to_deg
            ),
        );
    }
    Ok(())
}

fn fixtures(cfg: &BenchConfig) -> Result<(), Failure> {
    let f = &cfg.fixtures;
    range(
        "fixtures.c1_squareness_as",
        f.c1_squareness_as,
        -600.0,
        600.0,
        "the cube's squareness in arcsec from its certificate",
    )?;
    for (i, v) in f.mirror_m_as.iter().enumerate() {
        range(
            &format!("fixtures.mirror_m_as.{i}"),
            *v,
            -3600.0,
            3600.0,
            "the tilt of mirror M in arcsec",
        )?;
    }
    range(
        "fixtures.target_f_distance_m",
        f.target_f_distance_m,
        0.5,
        1000.0,
        "the distance from S1 to the target F in metres",
    )?;
    range(
        "fixtures.s1_centring_mm",
        f.s1_centring_mm,
        -1000.0,
        1000.0,
        "S1's centring offset in mm",
    )?;
    Ok(())
}

/// Every angle the procedure commands each shaft to (INS azimuth, star azimuth, star pitch),
/// degrees: the sweeps forward and back, the held-out positions, the reversal, zero and park.
pub fn planned_targets(cfg: &BenchConfig) -> [Vec<f64>; 3] {
    use crate::procedure::acquire::{held_out_azimuths_deg, held_out_pitches_deg};
    let p = &cfg.plan;
    let az: Vec<f64> = std::iter::once(0.0)
        .chain(p.azimuth_stations_deg())
        .chain(held_out_azimuths_deg())
        .collect();
    let mut star = az.clone();
    if p.pitch_reversal {
        star.push(180.0);
    }
    let pitch: Vec<f64> = std::iter::once(0.0)
        .chain(p.pitch_stations_deg())
        .chain(held_out_pitches_deg())
        .collect();
    let a = &cfg.axes;
    let with_park = |mut v: Vec<f64>, park: f64| {
        v.push(park);
        v
    };
    [
        with_park(az, a.ins_azimuth.park_deg),
        with_park(star, a.star_azimuth.park_deg),
        with_park(pitch, a.star_pitch.park_deg),
    ]
}

/// The whole plan inside the configured limits of each axis.
pub fn plan_within_limits(cfg: &BenchConfig) -> Result<(), Failure> {
    let p = &cfg.plan;
    let n = (p.pitch_to_deg - p.pitch_from_deg).abs() / p.pitch_step_deg;
    if (n - n.round()).abs() > 1e-6 {
        return fail(
            "plan.pitch_step_deg",
            format!(
                "{}° does not divide the sweep {} … {}° into whole steps: choose a step that does (e.g. 10° for -80 … 80°)",
                p.pitch_step_deg, p.pitch_from_deg, p.pitch_to_deg
            ),
        );
    }
    let targets = planned_targets(cfg);
    for ((name, a), t) in cfg.axes.iter().into_iter().zip(&targets) {
        if let Some(&bad) = t.iter().find(|&&d| d < a.min_deg || d > a.max_deg) {
            let key = if name == "star_pitch" {
                "plan.pitch_step_deg".to_string()
            } else {
                format!("axes.{name}.max_deg")
            };
            return fail(
                key,
                format!(
                    "the plan moves {name} to {bad}°, outside its limits [{}, {}]: change the plan or the limits (nothing has moved)",
                    a.min_deg, a.max_deg
                ),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::config::BenchConfig;

    const DEFAULT: &str = include_str!("../../bench-configs/default.toml");

    /// Set `key = value` in `[table]` of the default configuration and validate; the error
    /// comes with the text of the line it names.
    fn with(table: &str, key: &str, value: &str) -> Result<BenchConfig, (String, String)> {
        let header = format!("[{table}]");
        let mut lines: Vec<String> = DEFAULT.lines().map(str::to_string).collect();
        let start = lines
            .iter()
            .position(|l| l.starts_with(&header))
            .expect(table)
            + 1;
        let end = lines[start..]
            .iter()
            .position(|l| l.starts_with('['))
            .map_or(lines.len(), |e| start + e);
        let line = format!("{key} = {value}");
        match lines[start..end]
            .iter()
            .position(|l| l.split('=').next().is_some_and(|k| k.trim() == key))
        {
            Some(i) => lines[start + i] = line,
            None => lines.insert(start, line),
        }
        let text = lines.join("\n");
        BenchConfig::from_toml(&text, "x.toml").map_err(|e| {
            let e = e.to_string();
            let line: usize = e
                .split(':')
                .nth(1)
                .and_then(|l| l.parse().ok())
                .unwrap_or(0);
            let named = text.lines().nth(line.saturating_sub(1)).unwrap_or("");
            (e, named.to_string())
        })
    }

    /// Each hostile value of issue 12 is refused, naming the key at its line.
    #[test]
    fn hostile_values_are_refused_with_their_position() {
        let cases: &[(&str, &str, &str)] = &[
            ("plan", "pitch_step_deg", "1e-300"),
            ("plan", "azimuth_step_deg", "1e-300"),
            ("plan", "pitch_step_deg", "35.0"),
            ("plan", "pitch_step_deg", "nan"),
            ("plan", "pitch_from_deg", "-inf"),
            ("plan", "sets", "4000000000"),
            ("plan", "outlier_sigmas", "inf"),
            ("axes.star_pitch", "velocity_deg_s", "inf"),
            ("axes.star_pitch", "velocity_deg_s", "1e-300"),
            ("axes.star_pitch", "accel_deg_s2", "nan"),
            ("axes.star_pitch", "settle_dwell_ms", "9223372036854775807"),
            ("axes.star_pitch", "settle_window_as", "inf"),
            ("axes.star_pitch", "park_deg", "nan"),
            ("axes.star_pitch", "min_deg", "-inf"),
            ("axes.star_pitch", "max_deg", "inf"),
            ("axes.star_pitch", "gear_ratio", "inf"),
            ("axes.star_pitch", "counts_per_rev", "4294967295"),
            (
                "axes.star_pitch",
                "zero_offset_counts",
                "9223372036854775807",
            ),
            ("axes.ins_azimuth", "max_deg", "99999.0"),
            ("can", "heartbeat_timeout_ms", "9223372036854775807"),
            ("can", "heartbeat_timeout_ms", "0"),
            ("can", "heartbeat_timeout_ms", "100"),
            ("can", "sdo_timeout_ms", "0"),
            ("can", "bitrate", "0"),
            ("can", "bitrate", "12345"),
            ("theodolites.T1", "timeout_ms", "0"),
            (
                "theodolites.T1",
                "positioning_timeout_ms",
                "18446744073709551615",
            ),
            ("theodolites.T1", "retries", "4294967295"),
            ("theodolites.T1", "port", "\"tcp://host\""),
            ("theodolites.T1", "port", "\"tcp://host:70000\""),
            ("theodolites.T1", "port", "\"tcp://:4001\""),
            ("theodolites.T1", "port", "\"rfc2217://host:4001\""),
            ("fixtures", "c1_squareness_as", "nan"),
            ("fixtures", "mirror_m_as", "[10.0, -5.0, 3.0]"),
            ("fixtures", "mirror_m_as", "[10.0]"),
            ("fixtures", "mirror_m_as", "[nan, 0.0]"),
            ("fixtures", "target_f_distance_m", "0.0"),
            ("fixtures", "s1_centring_mm", "inf"),
            ("sim", "time_scale", "inf"),
            ("sim", "noise_as", "nan"),
            ("sim.truth", "eps_beta_as", "[inf, 0.0]"),
            ("sim.truth", "calib", "[35.0, -20.0, 0.6, 1.0]"),
            ("sim.truth", "ins_misalignment_as", "[nan, 0.0, 0.0]"),
            ("sim.instrument", "collimation_as", "-1.0"),
        ];
        for (table, key, value) in cases {
            let (e, line) = match with(table, key, value) {
                Ok(_) => panic!("[{table}] {key} = {value} was accepted"),
                Err(e) => e,
            };
            assert!(e.starts_with("x.toml:"), "{e}");
            assert!(
                line.starts_with(&format!("{key} = ")),
                "[{table}] {key} = {value}: {e} names the line `{line}`"
            );
        }
    }

    #[test]
    fn the_simulated_operators_answers_name_real_tasks_one_answer_each() {
        let text = |o: &str| format!("{DEFAULT}\n[sim.operator]\n{o}\n");
        let cfg = BenchConfig::from_toml(&text("repeat_at = [9]\nskip_at = [30, 31]"), "x.toml");
        assert_eq!(cfg.unwrap().sim.unwrap().operator.skip_at, [30, 31]);
        for (o, key) in [
            ("repeat_at = [0]", "sim.operator.repeat_at.0"),
            (
                "repeat_at = [3, 5]\nskip_at = [4, 5]",
                "sim.operator.skip_at.1",
            ),
        ] {
            let e = BenchConfig::from_toml(&text(o), "x.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{o}: {e}");
        }
    }

    #[test]
    fn a_tcp_port_without_a_port_number_names_the_key() {
        let (e, line) = with("theodolites.T1", "port", "\"tcp://host\"").unwrap_err();
        assert!(e.contains("theodolites.T1.port"), "{e}");
        assert!(e.contains("tcp://HOST:PORT"), "{e}");
        assert_eq!(line, "port = \"tcp://host\"");
    }

    #[test]
    fn pitch_step_35_names_the_overshooting_station() {
        let (e, _) = with("plan", "pitch_step_deg", "35.0").unwrap_err();
        assert!(e.contains("plan.pitch_step_deg"), "{e}");
        let (e, _) = with("plan", "pitch_step_deg", "30.0").unwrap_err();
        assert!(e.contains("whole steps"), "{e}");
    }

    #[test]
    fn plan_outside_the_limits_is_refused_at_validation() {
        // Park outside the limits, the reversal at 180°, held-out pitch beyond the limits.
        let (e, _) = with("axes.star_pitch", "max_deg", "74.0").unwrap_err();
        assert!(e.contains("outside"), "{e}");
        let text = DEFAULT
            .replacen("pitch_from_deg = -80.0", "pitch_from_deg = -40.0", 1)
            .replacen("pitch_to_deg = 80.0", "pitch_to_deg = 40.0", 1)
            .replacen("min_deg = -85.0", "min_deg = -50.0", 1)
            .replacen("max_deg = 85.0", "max_deg = 50.0", 1);
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("to -75°") || e.contains("to 75°"), "{e}");
    }

    #[test]
    fn a_socketcan_link_takes_any_can_rate_and_an_slcan_link_its_commands_rates() {
        let socketcan = |rate: &str| {
            let text = include_str!("../../bench-configs/real-bench-template.toml").replacen(
                "bitrate = 1000000 ",
                &format!("bitrate = {rate} "),
                1,
            );
            BenchConfig::from_toml(&text, "socketcan.toml").map(|c| c.can.bitrate)
        };
        // 83.333 kbit/s exists on real buses; the interface's own rate is checked at connect.
        assert_eq!(socketcan("83333").unwrap(), 83_333);
        for bad in ["4000", "2000000"] {
            let e = socketcan(bad).unwrap_err().to_string();
            assert!(e.contains("can.bitrate"), "{e}");
        }
        let e = with("can", "bitrate", "83333").unwrap_err().0;
        assert!(e.contains("SLCAN") && e.contains("100000"), "{e}");
    }

    #[test]
    fn sane_variations_pass() {
        for (table, key, value) in [
            ("plan", "pitch_step_deg", "5.0"),
            ("plan", "azimuth_step_deg", "30.0"),
            ("can", "heartbeat_timeout_ms", "1000"),
            ("can", "bitrate", "500000"),
            // Every rate of the SLCAN command set (S0 … S8), not only the usual four.
            ("can", "bitrate", "100000"),
            ("can", "bitrate", "800000"),
            ("axes.star_pitch", "velocity_deg_s", "1.0"),
            ("fixtures", "c1_squareness_as", "-3.5"),
            ("theodolites.T1", "port", "\"tcp://192.168.1.50:4001\""),
            ("theodolites.T1", "port", "\"tcp://[fe80::1]:4001\""),
            ("theodolites.T1", "port", "\"/dev/ttyUSB0\""),
        ] {
            with(table, key, value).unwrap_or_else(|e| panic!("{key} = {value}: {}", e.0));
        }
    }
}
