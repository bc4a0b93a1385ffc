//! Scenario files for `shaftcal sim serve --scenario FILE`: a timeline of control commands in
//! simulated time, kept in another team's repository (docs/simulator.md §9).
//!
//! ```toml
//! seed = 7                       # optional: the simulation's seed
//!
//! [[step]]
//! at_s = 2.0                     # simulated seconds since the start
//! cmd = "inject"                 # then the fields of one control command
//! node = 3
//! fault = { kind = "heartbeat_loss" }
//! ```
//!
//! The whole file is checked before the simulation starts: a bad step is refused with
//! file:line:column and nothing runs. Steps run in the order of `at_s` (ties in file order).

use std::path::Path;

use serde_json::Value;

use super::control::Command;
use crate::config::{ConfigError, span};

/// One step: when, and what.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Simulated seconds since the start.
    pub at_s: f64,
    /// The command.
    pub command: Command,
    /// 1-based line of the step in its file (for the log).
    pub line: usize,
}

/// A loaded scenario.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scenario {
    /// The seed it asks for.
    pub seed: Option<u64>,
    /// The steps, in the order they run.
    pub steps: Vec<Step>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    step: Vec<toml::Spanned<toml::Table>>,
}

impl Scenario {
    /// Read and check a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Read a scenario file and check it against the bench of `cfg` (its theodolites and drives).
    pub fn load_for(path: &Path, cfg: &crate::config::BenchConfig) -> Result<Self, ConfigError> {
        let s = Self::from_file(path)?;
        let names: Vec<&str> = cfg.theodolites.keys().map(String::as_str).collect();
        let nodes: Vec<u8> = cfg
            .axes
            .iter()
            .into_iter()
            .map(|(_, a)| a.node_id)
            .collect();
        s.check_devices(&path.display().to_string(), &names, &nodes)?;
        Ok(s)
    }

    /// Check that every step names a device of the bench: theodolites by their configured
    /// names, drives by their node ids (`name` is the file name for messages).
    pub fn check_devices(
        &self,
        name: &str,
        theodolites: &[&str],
        nodes: &[u8],
    ) -> Result<(), ConfigError> {
        for step in &self.steps {
            let (theodolite, node) = match &step.command {
                Command::Inject {
                    theodolite, node, ..
                }
                | Command::Clear { theodolite, node } => (theodolite.as_deref(), *node),
                Command::Point { theodolite, .. } => (Some(theodolite.as_str()), None),
                _ => (None, None),
            };
            let message = match (theodolite, node) {
                (Some(t), _) if !theodolites.contains(&t) => Some(format!(
                    "no theodolite {t:?} on this bench: it has {}",
                    theodolites.join(", ")
                )),
                (_, Some(n)) if !nodes.contains(&n) => Some(format!(
                    "no drive with node id {n} on this bench: the drives are nodes {}",
                    nodes
                        .iter()
                        .map(u8::to_string)
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
                _ => None,
            };
            if let Some(message) = message {
                return Err(ConfigError::At {
                    path: name.to_string(),
                    line: step.line,
                    column: 1,
                    message,
                });
            }
        }
        Ok(())
    }

    /// Check a scenario's text (`name` is the file name for messages).
    pub fn parse(text: &str, name: &str) -> Result<Self, ConfigError> {
        let at = |offset: usize, message: String| {
            let (line, column) = span::line_col(text, offset);
            ConfigError::At {
                path: name.to_string(),
                line,
                column,
                message,
            }
        };
        let file: File = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start);
            at(offset, e.message().to_string())
        })?;
        let mut steps = Vec::with_capacity(file.step.len());
        for (k, spanned) in file.step.into_iter().enumerate() {
            let offset = spanned.span().start;
            let mut table = spanned.into_inner();
            let n = k + 1;
            let at_s = match table.remove("at_s") {
                Some(toml::Value::Float(x)) => x,
                Some(toml::Value::Integer(i)) => i as f64,
                Some(_) => {
                    return Err(at(
                        offset,
                        format!("step {n}: at_s must be a number of seconds"),
                    ));
                }
                None => {
                    return Err(at(
                        offset,
                        format!("step {n}: no at_s (simulated seconds since the start)"),
                    ));
                }
            };
            if !at_s.is_finite() || at_s < 0.0 {
                return Err(at(
                    offset,
                    format!("step {n}: at_s = {at_s}: use seconds from 0 on"),
                ));
            }
            let json =
                serde_json::to_value(&table).map_err(|e| at(offset, format!("step {n}: {e}")))?;
            let command: Command = serde_json::from_value(json).map_err(|e| {
                at(
                    offset,
                    format!(
                        "step {n}: {e} (a step holds at_s and the fields of one control command, docs/simulator.md §7)"
                    ),
                )
            })?;
            if let Err(e) = super::control::check(&command) {
                return Err(at(offset, format!("step {n}: {e}")));
            }
            let (line, _) = span::line_col(text, offset);
            steps.push(Step {
                at_s,
                command,
                line,
            });
        }
        steps.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Ok(Scenario {
            seed: file.seed,
            steps,
        })
    }
}

/// A step's command as the control channel writes it (for the log).
pub fn command_json(c: &Command) -> Value {
    serde_json::to_value(c).unwrap_or(Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
seed = 7

[[step]]
at_s = 5
cmd = "clear"
node = 3

[[step]]
at_s = 1.5
cmd = "inject"
node = 3
fault = { kind = "heartbeat_loss" }

[[step]]
at_s = 2.0
cmd = "inject"
theodolite = "T1"
fault = { kind = "late", delay = 2.5 }
every = true
"#;

    #[test]
    fn steps_run_in_time_order_and_keep_their_lines() {
        let s = Scenario::parse(GOOD, "s.toml").unwrap();
        assert_eq!(s.seed, Some(7));
        let at: Vec<f64> = s.steps.iter().map(|s| s.at_s).collect();
        assert_eq!(at, [1.5, 2.0, 5.0]);
        assert_eq!(s.steps[0].line, 9);
        assert!(matches!(
            s.steps[2].command,
            Command::Clear { node: Some(3), .. }
        ));
    }

    #[test]
    fn a_step_naming_a_device_the_bench_lacks_is_refused_with_its_line() {
        let s = Scenario::parse(GOOD, "s.toml").unwrap();
        assert!(s.check_devices("s.toml", &["T1", "T2"], &[1, 2, 3]).is_ok());
        let e = s
            .check_devices("s.toml", &["T2"], &[1, 2, 3])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("s.toml:15:1: no theodolite \"T1\""), "{e}");
        let e = s
            .check_devices("s.toml", &["T1"], &[1, 2])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("s.toml:9:1: no drive with node id 3"), "{e}");
    }

    proptest::proptest! {
        /// Any text is a scenario or a refusal with a position inside the text, never a panic.
        #[test]
        fn any_text_is_read_or_refused_with_a_position(text in "(\\[\\[step\\]\\]\n|at_s = [-0-9.e]{1,6}\n|cmd = \"[a-z_]{0,8}\"\n|node = [0-9]{1,3}\n|fault = \\{ kind = \"[a-z_]{0,16}\" \\}\n|.{0,20}\n){0,12}") {
            if let Err(e) = Scenario::parse(&text, "s.toml") {
                let lines = text.lines().count().max(1);
                if let ConfigError::At { line, .. } = e {
                    proptest::prop_assert!(line <= lines + 1, "line {} of {}", line, lines);
                }
            }
        }
    }

    #[test]
    fn a_bad_step_is_refused_with_its_position() {
        for (text, line, why) in [
            ("[[step]]\ncmd = \"status\"\n", 1, "no at_s"),
            (
                "[[step]]\nat_s = 1\ncmd = \"fly\"\n",
                1,
                "unknown variant `fly`",
            ),
            ("\n\n[[step]]\nat_s = -1\ncmd = \"pause\"\n", 3, "from 0 on"),
            (
                "[[step]]\nat_s = 1\ncmd = \"inject\"\nnode = 3\nfault = { kind = \"melt\" }\n",
                1,
                "fault: unknown variant `melt`",
            ),
            (
                "[[step]]\nat_s = 1\ncmd = \"time\"\nrate = -2\n",
                1,
                "use 0",
            ),
            ("sed = 1\n", 1, "unknown field `sed`"),
            ("[[step]\n", 1, ""),
        ] {
            let e = Scenario::parse(text, "s.toml").unwrap_err().to_string();
            assert!(e.starts_with(&format!("s.toml:{line}:")), "{text}: {e}");
            assert!(e.contains(why), "{text}: {e}");
        }
    }
}
