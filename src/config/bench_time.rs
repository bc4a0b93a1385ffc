//! The configuration of bench time and of the uncertainty the plan must reach (`shaftcal plan`):
//! the operator's times, the bench rule on motion during readings (`[bench_time]`), and optional
//! 1-sigma limits of the estimates (`[sigma_limits]`). The instruments' own times are keys of
//! each `[theodolites.X]` table; the drives' motion profiles are the `[axes.*]` keys.

use serde::{Deserialize, Serialize};

/// Operator times and the bench rule, seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BenchTime {
    /// The operator sets an instrument up at a station: carry, centre, level, point at the
    /// target. Default 180 s.
    pub setup_s: f64,
    /// The operator re-levels an instrument between the sets of a sighting. Default 45 s.
    pub relevel_s: f64,
    /// The operator adjusts the INS case by the measured misalignment (steps 1–3). Default 300 s.
    pub adjust_ins_s: f64,
    /// Whether a shaft may move while any instrument reads (any target). By default it may not:
    /// motion can shake a bench at the arcsecond level.
    pub motion_while_reading: bool,
    /// How the run takes the plan's actions: `"sequential"` (the default: one after the other)
    /// or `"overlapped"` (each as soon as every earlier action it conflicts with has ended, the
    /// schedule `shaftcal plan` predicts as "overlapped"; the same measurements and estimates).
    pub schedule: RunSchedule,
}

/// How the run takes the plan's actions (`bench_time.schedule`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunSchedule {
    /// One action after the other, in plan order.
    #[default]
    Sequential,
    /// Actions that use different instruments and shafts side by side (`plan::execute`).
    Overlapped,
}

impl RunSchedule {
    /// The configuration's word for it.
    pub fn as_str(self) -> &'static str {
        match self {
            RunSchedule::Sequential => "sequential",
            RunSchedule::Overlapped => "overlapped",
        }
    }
}

impl Default for BenchTime {
    fn default() -> Self {
        BenchTime {
            setup_s: 180.0,
            relevel_s: 45.0,
            adjust_ins_s: 300.0,
            motion_while_reading: false,
            schedule: RunSchedule::Sequential,
        }
    }
}

/// Optional 1-sigma limits the plan must reach, arcsec. The shaft tilts use
/// `limits.tilt_sigma_max_as`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SigmaLimits {
    /// Largest acceptable 1-sigma of ΔH_z, ρx and ρy (steps 4–5).
    pub offset_as: Option<f64>,
    /// Largest acceptable 1-sigma of the INS alignment (heading, pitch, roll; steps 1–3).
    pub alignment_as: Option<f64>,
}

/// Check the keys of this file; on error the dotted key and what to do.
pub fn validate(
    t: &BenchTime,
    s: &SigmaLimits,
    theodolites: &std::collections::BTreeMap<String, super::TheodoliteConfig>,
) -> Result<(), (String, String)> {
    let time = |v: f64| v >= 0.0 && v.is_finite();
    for (key, v) in [
        ("bench_time.setup_s", t.setup_s),
        ("bench_time.relevel_s", t.relevel_s),
        ("bench_time.adjust_ins_s", t.adjust_ins_s),
    ] {
        if !time(v) {
            return Err((
                key.into(),
                format!("{v} is not a duration: give seconds ≥ 0"),
            ));
        }
    }
    for (key, v) in [
        ("sigma_limits.offset_as", s.offset_as),
        ("sigma_limits.alignment_as", s.alignment_as),
    ] {
        if let Some(v) = v
            && !(v > 0.0 && v.is_finite())
        {
            return Err((
                key.into(),
                format!("{v} is not a possible limit: give a positive number or leave it out"),
            ));
        }
    }
    for (name, th) in theodolites {
        for (key, v) in [
            ("face_change_s", th.face_change_s),
            ("positioning_s", th.positioning_s),
            ("measure_s", th.measure_s),
        ] {
            if !time(v) {
                return Err((
                    format!("theodolites.{name}.{key}"),
                    format!("{v} is not a duration: give seconds ≥ 0"),
                ));
            }
        }
        if let Some(v) = th.reading_sigma_as
            && !(v > 0.0 && v.is_finite())
        {
            return Err((
                format!("theodolites.{name}.reading_sigma_as"),
                format!("{v} is not a reading noise: give arcsec > 0 or leave it out"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::config::BenchConfig;

    const DEFAULT: &str = include_str!("../../bench-configs/default.toml");

    #[test]
    fn defaults_and_bad_values_are_located() {
        let cfg = BenchConfig::from_toml(DEFAULT, "d.toml").unwrap();
        assert_eq!(cfg.bench_time.setup_s, 180.0);
        assert!(!cfg.bench_time.motion_while_reading);
        assert_eq!(cfg.theodolites["T1"].face_change_s, 4.5);
        assert_eq!(cfg.sigma_limits.offset_as, None);
        let text = format!("{DEFAULT}\n[bench_time]\nsetup_s = -5.0\n");
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        let line = text.lines().position(|l| l.starts_with("setup_s")).unwrap() + 1;
        assert!(e.starts_with(&format!("x.toml:{line}:")), "{e}");
        assert!(e.contains("bench_time.setup_s"), "{e}");
        let text = DEFAULT.replacen("[theodolites.T2]", "[theodolites.T2]\nmeasure_s = -1.0", 1);
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("theodolites.T2.measure_s"), "{e}");
        let text = format!("{DEFAULT}\n[sigma_limits]\noffset_as = 0.0\n");
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sigma_limits.offset_as"), "{e}");
    }
}
