//! `shaftcal model eval` (the model's JSON interface) and `shaftcal model budget` (the error
//! budget and its Monte Carlo).

use std::io::Read as _;
use std::process::ExitCode;

use anyhow::Context as _;

use shaftcal::budget::{self, BudgetConfig};

use super::args::BudgetArgs;
use super::status;

/// Evaluate a document (a file, or standard input for none or `-`): 0 every case answered, 1
/// some cases failed (their `error` fields), 2 the document refused.
pub fn eval(file: Option<std::path::PathBuf>) -> anyhow::Result<ExitCode> {
    let text = match file.as_deref() {
        None => read_stdin()?,
        Some(p) if p.as_os_str() == "-" => read_stdin()?,
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?
        }
    };
    match shaftcal::model_eval::eval_document(&text) {
        Ok(out) => {
            outln!("{}", serde_json::to_string_pretty(&out.document)?)?;
            if out.failed > 0 {
                eprintln!("{} case(s) failed: see their \"error\" fields", out.failed);
                Ok(status::not_met())
            } else {
                Ok(ExitCode::SUCCESS)
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            Ok(status::error())
        }
    }
}

fn read_stdin() -> anyhow::Result<String> {
    let mut s = String::new();
    std::io::stdin()
        .read_to_string(&mut s)
        .context("cannot read standard input")?;
    Ok(s)
}

/// The error budget with the flags' overrides, its files written to `--out`.
pub fn budget(args: BudgetArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = match &args.config {
        Some(p) => BudgetConfig::from_file(p)?,
        None => BudgetConfig::default(),
    };
    apply_overrides(&mut cfg, &args);
    cfg.validate()?;
    let result = budget::compute(&cfg);
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let mc = (cfg.monte_carlo.draws > 0).then(|| budget::monte_carlo::run(&cfg, threads));
    let written = budget::report::write_all(&args.out, &cfg, &result, mc.as_ref())?;
    if args.json {
        let doc = serde_json::json!({ "budget": result, "monte_carlo": mc, "files": written });
        outln!("{}", serde_json::to_string_pretty(&doc)?)?;
    } else {
        out!("{}", budget::report::summary_text(&result, mc.as_ref()))?;
        outln!()?;
        outln!("Wrote {} files to {}:", written.len(), args.out.display())?;
        for p in &written {
            outln!("  {}", p.display())?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn apply_overrides(cfg: &mut BudgetConfig, a: &BudgetArgs) {
    let p = &mut cfg.params;
    if let Some(v) = a.eps_beta_as {
        p.eps_beta_as = v;
    }
    if let Some(v) = a.eps_gamma_as {
        p.eps_gamma_as = v;
    }
    if let Some(v) = a.eps_theta_as {
        p.eps_theta_as = v;
    }
    if let Some(v) = a.mount_ins_as {
        p.mount_ins_as = v;
    }
    if let Some(v) = a.mount_star_as {
        p.mount_star_as = v;
    }
    if let Some(v) = a.calib {
        p.calib = v;
    }
    if let Some(v) = a.carrier_deg {
        cfg.carrier_deg = v;
    }
    if let Some(n) = a.points {
        cfg.grid.n = n;
    }
    if let Some([from, to]) = a.theta_range_deg {
        cfg.grid.from_deg = from;
        cfg.grid.to_deg = to;
    }
    if let Some(ks) = &a.turns_scale {
        cfg.schedules = ks
            .iter()
            .enumerate()
            .map(|(i, &k)| shaftcal::sim::model::sweep::Schedule {
                name: char::from(b'A' + (i % 26) as u8).to_string(),
                turns_scale: k,
                beta_sign: 1.0,
                gamma_sign: -1.0,
            })
            .collect();
        if !cfg
            .schedules
            .iter()
            .any(|s| s.name == cfg.reference_schedule)
        {
            cfg.reference_schedule = cfg
                .schedules
                .last()
                .map(|s| s.name.clone())
                .unwrap_or_default();
        }
    }
    if let Some(t) = &a.carrier_tilts_deg {
        cfg.carrier_tilts_deg = t.clone();
    }
    if let Some(r) = &a.reference_schedule {
        cfg.reference_schedule = r.clone();
    }
    let mc = &mut cfg.monte_carlo;
    if let Some(n) = a.monte_carlo {
        mc.draws = n;
    }
    if let Some(s) = a.seed {
        mc.seed = s;
    }
    let s = &mut mc.sigma;
    if let Some(v) = a.sigma_eps_beta_as {
        s.eps_beta_as = v;
    }
    if let Some(v) = a.sigma_eps_gamma_as {
        s.eps_gamma_as = v;
    }
    if let Some(v) = a.sigma_eps_theta_as {
        s.eps_theta_as = v;
    }
    if let Some(v) = a.sigma_mount_ins_as {
        s.mount_ins_as = v;
    }
    if let Some(v) = a.sigma_mount_star_as {
        s.mount_star_as = v;
    }
}
