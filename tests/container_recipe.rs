//! The container recipe `sim/Dockerfile`, checked without a Docker engine (CI has none): parsed
//! with a real Dockerfile parser (`parse-dockerfile`, which refuses unknown instructions), its
//! stages and references checked, its build context replayed into a temporary directory for
//! cargo, and its ENTRYPOINT + CMD run through the real binary with the container paths mapped
//! to the repository and a temporary directory. The image itself is not built here.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use parse_dockerfile::{Command as Cmd, Dockerfile, Instruction, Source};

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn recipe_text() -> String {
    std::fs::read_to_string(repo().join("sim/Dockerfile")).expect("sim/Dockerfile")
}

fn parse(text: &str) -> Dockerfile<'_> {
    parse_dockerfile::parse(text).unwrap_or_else(|e| panic!("sim/Dockerfile does not parse: {e}"))
}

/// One stage, reduced to what the checks need.
#[derive(Debug, Default)]
struct Stage {
    image: String,
    name: String,
    workdir: Option<String>,
    /// (`--from` stage, sources, destination).
    copies: Vec<(Option<String>, Vec<String>, String)>,
    runs: Vec<String>,
    user: Option<String>,
    expose: Vec<String>,
    entrypoint: Option<Vec<String>>,
    cmd: Option<Vec<String>>,
    healthcheck: Option<Vec<String>>,
}

fn exec_form(c: &Cmd<'_>, what: &str) -> Vec<String> {
    match c {
        Cmd::Exec(v) => v.value.iter().map(|s| s.value.to_string()).collect(),
        Cmd::Shell(s) => panic!("{what} must be in exec (JSON) form, not `{}`", s.value),
        _ => panic!("{what}: an unknown command form"),
    }
}

fn stages(df: &Dockerfile<'_>) -> Vec<Stage> {
    df.stages()
        .map(|st| {
            let mut s = Stage {
                image: st.from.image.value.to_string(),
                name: st
                    .from
                    .as_
                    .as_ref()
                    .map(|(_, n)| n.value.to_string())
                    .unwrap_or_default(),
                ..Stage::default()
            };
            for ins in st.instructions {
                match ins {
                    Instruction::Workdir(w) => s.workdir = Some(w.arguments.value.to_string()),
                    Instruction::Copy(c) => {
                        let from = c
                            .options
                            .iter()
                            .find(|f| f.name.value == "from")
                            .and_then(|f| f.value.as_ref())
                            .map(|v| v.value.to_string());
                        let src = c
                            .src
                            .iter()
                            .map(|x| match x {
                                Source::Path(p) => p.value.to_string(),
                                _ => panic!("COPY sources are paths here, not here-documents"),
                            })
                            .collect();
                        s.copies.push((from, src, c.dest.value.to_string()));
                    }
                    Instruction::Add(_) => panic!("use COPY, not ADD"),
                    Instruction::Run(r) => s.runs.push(match &r.arguments {
                        Cmd::Exec(v) => {
                            let a: Vec<String> =
                                v.value.iter().map(|a| a.value.to_string()).collect();
                            a.join(" ")
                        }
                        Cmd::Shell(x) => x.value.to_string(),
                        _ => panic!("RUN: an unknown command form"),
                    }),
                    Instruction::User(u) => s.user = Some(u.arguments.value.to_string()),
                    Instruction::Expose(e) => {
                        s.expose
                            .extend(e.arguments.iter().map(|a| a.value.to_string()));
                    }
                    Instruction::Entrypoint(e) => {
                        s.entrypoint = Some(exec_form(&e.arguments, "ENTRYPOINT"));
                    }
                    Instruction::Cmd(c) => s.cmd = Some(exec_form(&c.arguments, "CMD")),
                    Instruction::Healthcheck(h) => match &h.arguments {
                        parse_dockerfile::HealthcheckArguments::Cmd { arguments, .. } => {
                            s.healthcheck = Some(exec_form(arguments, "HEALTHCHECK CMD"));
                        }
                        _ => panic!("HEALTHCHECK NONE in the recipe"),
                    },
                    _ => {}
                }
            }
            s
        })
        .collect()
}

/// The workspace's `rust-version` from the root Cargo.toml.
fn rust_version() -> String {
    let text = std::fs::read_to_string(repo().join("Cargo.toml")).unwrap();
    let doc: toml::Table = toml::from_str(&text).unwrap();
    doc["workspace"]["package"]["rust-version"]
        .as_str()
        .expect("[workspace.package] rust-version")
        .to_string()
}

#[test]
fn stages_are_named_referenced_correctly_and_on_the_right_images() {
    let text = recipe_text();
    let df = parse(&text);
    let st = stages(&df);
    assert_eq!(st.len(), 2, "a build and a runtime stage");
    let mut seen = BTreeSet::new();
    for s in &st {
        assert!(!s.name.is_empty(), "stage `{}` has no AS name", s.image);
        assert!(seen.insert(s.name.clone()), "stage name {} twice", s.name);
    }
    // Every `COPY --from` names an earlier stage (not an image, not itself, not a later one).
    for (k, s) in st.iter().enumerate() {
        for (from, _, _) in &s.copies {
            if let Some(f) = from {
                assert!(
                    st[..k].iter().any(|e| &e.name == f),
                    "stage {}: COPY --from={f} is not an earlier stage",
                    s.name
                );
            }
        }
        assert!(
            !s.image.ends_with(":latest") && s.image.contains(':'),
            "{}: pin the image tag",
            s.image
        );
    }
    let (build, runtime) = (&st[0], &st[1]);
    assert_eq!(
        build.image,
        format!("rust:{}-bookworm", rust_version()),
        "the build image follows [workspace.package] rust-version"
    );
    assert_eq!(runtime.image, "debian:bookworm-slim");
    assert!(
        build
            .runs
            .iter()
            .any(|r| r.trim() == "cargo build --release --locked --bin shaftcal"),
        "{:?}",
        build.runs
    );
    // The binary comes from where the build stage's cargo puts it.
    let workdir = build.workdir.as_deref().expect("build WORKDIR");
    let bin = format!("{workdir}/target/release/shaftcal");
    assert!(
        runtime
            .copies
            .iter()
            .any(|(f, src, dst)| f.as_deref() == Some(build.name.as_str())
                && src == std::slice::from_ref(&bin)
                && dst == "/usr/local/bin/shaftcal"),
        "{:?}",
        runtime.copies
    );
    // Nothing runs as root at run time.
    let user = runtime.user.as_deref().expect("USER in the runtime stage");
    let uid = user.split(':').next().unwrap();
    assert!(uid != "root" && uid != "0", "USER {user}");
    assert!(
        runtime
            .runs
            .iter()
            .any(|r| r.contains(&format!("--uid {uid}"))),
        "USER {uid} is created in the image"
    );
    assert_eq!(
        runtime.entrypoint.as_deref(),
        Some(&["shaftcal".to_string(), "sim".into(), "serve".into()][..])
    );
    assert!(runtime.cmd.is_some() && build.entrypoint.is_none());
}

#[test]
fn every_copy_source_exists_and_the_copied_workspace_is_what_cargo_needs() {
    let text = recipe_text();
    let df = parse(&text);
    let st = stages(&df);
    let ctx = tempfile::tempdir().unwrap();
    let build = &st[0];
    let workdir = build.workdir.clone().unwrap();
    for s in &st {
        for (from, src, dst) in &s.copies {
            if from.is_some() {
                continue;
            }
            for p in src {
                assert!(!p.contains(['*', '?', '[']), "no globs: {p}");
                assert!(repo().join(p).exists(), "COPY {p}: not in the repository");
            }
            if s.name != build.name {
                continue;
            }
            // Replay the build stage's copies (destinations relative to its WORKDIR).
            let dst = dst.strip_prefix(&workdir).unwrap_or(dst);
            let dst = ctx
                .path()
                .join(dst.trim_start_matches("./").trim_start_matches('/'));
            for p in src {
                let from = repo().join(p);
                let to = if dst.to_string_lossy().ends_with('/') || src.len() > 1 {
                    dst.join(Path::new(p).file_name().unwrap())
                } else {
                    dst.clone()
                };
                copy_tree(&from, &to);
            }
        }
    }
    // `sqlx::migrate!()` embeds ./migrations at compile time.
    assert!(
        ctx.path()
            .join("migrations")
            .read_dir()
            .unwrap()
            .next()
            .is_some()
    );
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let target = ctx.path().join("target");
    // The lock file matches the copied manifests (`--locked` in the recipe). Resolved for this
    // machine's platform only: offline, cargo has only the packages this platform builds with
    // (the lock also lists others', e.g. Android's, which a fresh machine never downloaded).
    let host = host_triple(&cargo);
    let out = Command::new(&cargo)
        .args(["metadata", "--format-version", "1", "--locked", "--offline"])
        .args(["--filter-platform", &host])
        .current_dir(ctx.path())
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cargo metadata --locked in the replayed build context: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Every declared target's files are there: cargo loads the whole manifest (the [[bench]]
    // entries included) before it looks for the bin, so asking for a bin that does not exist
    // fails with "no bin target" only when nothing else is missing. Nothing is compiled.
    let out = Command::new(&cargo)
        .args(["build", "--locked", "--offline", "--bin", "no-such-bin"])
        .current_dir(ctx.path())
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no bin target named `no-such-bin`"),
        "the replayed build context is incomplete: {err}"
    );
}

/// The host's target triple, as rustc states it.
fn host_triple(cargo: &str) -> String {
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| {
        Path::new(cargo)
            .with_file_name("rustc")
            .to_string_lossy()
            .into_owned()
    });
    let out = Command::new(&rustc)
        .arg("-vV")
        .output()
        .or_else(|_| Command::new("rustc").arg("-vV").output())
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("rustc -vV names the host")
        .to_string()
}

fn copy_tree(from: &Path, to: &Path) {
    if from.is_dir() {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            copy_tree(&e.path(), &to.join(e.file_name()));
        }
    } else {
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(from, to).unwrap();
    }
}

/// A base port with `n` free consecutive ports after it, on the loopback interface.
fn free_ports(n: u16) -> u16 {
    for _ in 0..50 {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let base = l.local_addr().unwrap().port();
        drop(l);
        if base.checked_add(n).is_some()
            && (0..n).all(|k| std::net::TcpListener::bind(("127.0.0.1", base + k)).is_ok())
        {
            return base;
        }
    }
    panic!("no {n} consecutive free ports");
}

fn arg_after<'a>(args: &'a [String], flag: &str) -> &'a str {
    let i = args
        .iter()
        .position(|a| a == flag)
        .unwrap_or_else(|| panic!("CMD has no {flag}: {args:?}"));
    &args[i + 1]
}

#[test]
fn entrypoint_and_cmd_start_the_real_binary_on_the_exposed_ports() {
    let help = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(["sim", "serve", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("--tcp") && help.contains("--control-socket"),
        "`shaftcal sim serve` has no --tcp / --control-socket yet:\n{help}"
    );

    let text = recipe_text();
    let df = parse(&text);
    let st = stages(&df);
    let runtime = st.last().unwrap();
    let entry = runtime.entrypoint.clone().unwrap();
    let cmd = runtime.cmd.clone().unwrap();
    assert_eq!(entry[0], "shaftcal");

    // Container paths → repository paths (what COPY put there) and a temporary directory.
    let copied: BTreeMap<&str, &str> = runtime
        .copies
        .iter()
        .filter(|(f, _, _)| f.is_none())
        .map(|(_, src, dst)| (dst.as_str(), src[0].as_str()))
        .collect();
    let socket_in_image = arg_after(&cmd, "--control-socket").to_string();
    let socket_dir = Path::new(&socket_in_image)
        .parent()
        .unwrap()
        .to_str()
        .unwrap();
    assert!(
        runtime
            .runs
            .iter()
            .any(|r| r.contains("install -d -o shaftcal") && r.contains(socket_dir)),
        "the image creates {socket_dir} for the non-root user"
    );
    let tcp_in_image = arg_after(&cmd, "--tcp").to_string();
    let (host, port) = tcp_in_image.rsplit_once(':').unwrap();
    assert_eq!(host, "0.0.0.0", "reachable through `docker run -p`");
    let base_in_image: u16 = port.parse().unwrap();

    let config = repo().join(copied[cmd[0].as_str()]);
    let bench = shaftcal::config::BenchConfig::from_file(&config).unwrap();
    let names: Vec<String> = bench.theodolites.keys().cloned().collect();
    let n = names.len() as u16;
    let exposed: Vec<String> = (0..n)
        .map(|k| format!("{}/tcp", base_in_image + k))
        .collect();
    assert_eq!(
        runtime.expose, exposed,
        "EXPOSE = one port per theodolite from --tcp"
    );

    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("control.sock");
    let base = free_ports(n);
    let args: Vec<String> = entry[1..]
        .iter()
        .chain(&cmd)
        .map(|a| {
            if let Some(src) = copied.get(a.as_str()) {
                repo().join(src).display().to_string()
            } else if *a == socket_in_image {
                socket.display().to_string()
            } else if *a == tcp_in_image {
                format!("127.0.0.1:{base}")
            } else {
                a.clone()
            }
        })
        .collect();
    // As in a container started without -i: standard input closed.
    let mut child = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the first line within 60 s");
    let ep: serde_json::Value =
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
    for (k, name) in names.iter().enumerate() {
        assert_eq!(
            ep["tcp"][name].as_str(),
            Some(format!("127.0.0.1:{}", base + k as u16).as_str()),
            "{line}"
        );
        assert!(ep["theodolites"][name].as_str().is_some(), "{line}");
    }
    assert_eq!(
        ep["control"].as_str(),
        Some(socket.to_str().unwrap()),
        "{line}"
    );

    // With the control socket, closed stdin does not stop the server.
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        child.try_wait().unwrap().is_none(),
        "exited with stdin closed"
    );

    // A theodolite answers on its TCP port.
    let mut t = TcpStream::connect(("127.0.0.1", base)).unwrap();
    t.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    t.write_all(b"%R1Q,0:\r\n").unwrap();
    let mut reply = String::new();
    BufReader::new(&t).read_line(&mut reply).unwrap();
    assert_eq!(reply, "%R1P,0,0:0\r\n");

    // The HEALTHCHECK's request gets `"ok":true` on the control socket.
    let hc = runtime.healthcheck.clone().expect("HEALTHCHECK");
    let script = hc.last().unwrap();
    assert!(script.contains(&socket_in_image), "{script}");
    let request = script
        .split_once("printf '")
        .and_then(|(_, r)| r.split_once("\\n'"))
        .map(|(r, _)| r)
        .expect("printf '<request>\\n'");
    let _: serde_json::Value = serde_json::from_str(request).unwrap();
    let mut c = UnixStream::connect(&socket).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    c.write_all(format!("{request}\n").as_bytes()).unwrap();
    let mut reply = String::new();
    BufReader::new(&c).read_line(&mut reply).unwrap();
    assert!(reply.contains("\"ok\":true"), "{reply}");
    drop(c);

    // SIGTERM (what `docker stop` sends, STOPSIGNAL) ends it cleanly.
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("still running 20 s after SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
}
