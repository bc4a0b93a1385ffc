//! `shaftcal ports`: the serial ports and CAN interfaces of this machine, so that a bench
//! configuration can name the right ones (stable `/dev/serial/by-id/…` names, USB vendor,
//! product and serial; each CAN interface's state and bit rate).

use std::path::{Path, PathBuf};

use serde::Serialize;

/// A serial port.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SerialPort {
    /// The device, e.g. `/dev/ttyUSB0`.
    pub path: String,
    /// Its stable name under `/dev/serial/by-id/`, if udev made one: the name to configure.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub by_id: Option<String>,
    /// `usb`, `pci`, `bluetooth` or `other`.
    pub kind: &'static str,
    /// What a USB port's device says of itself.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub usb: Option<UsbDevice>,
}

/// A USB serial adapter.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct UsbDevice {
    /// Vendor id, 4 hex digits.
    pub vendor_id: String,
    /// Product id, 4 hex digits.
    pub product_id: String,
    /// The adapter's serial number.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serial: Option<String>,
    /// Manufacturer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manufacturer: Option<String>,
    /// Product.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub product: Option<String>,
}

/// A SocketCAN interface.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CanInterface {
    /// The interface, e.g. `can0`.
    pub name: String,
    /// Its operational state (`up`, `down`, `unknown` for a virtual one).
    pub state: String,
    /// The bit rate it runs at, bit/s; absent for a virtual interface or one not configured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bitrate: Option<u32>,
}

/// Everything found.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Ports {
    /// Serial ports.
    pub serial: Vec<SerialPort>,
    /// CAN interfaces.
    pub can: Vec<CanInterface>,
    /// What could not be read (each with its reason).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<String>,
}

/// The `/dev/serial/by-id` links, by the device they point at.
fn by_id_links(dir: &Path) -> Vec<(PathBuf, String)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let link = e.path();
            let target = std::fs::canonicalize(&link).ok()?;
            Some((target, link.display().to_string()))
        })
        .collect()
}

/// The serial ports and CAN interfaces of this machine.
pub fn list() -> Ports {
    let mut out = Ports::default();
    let links = by_id_links(Path::new("/dev/serial/by-id"));
    match tokio_serial::available_ports() {
        Ok(ports) => {
            for p in ports {
                let canonical = std::fs::canonicalize(&p.port_name).ok();
                let by_id = links
                    .iter()
                    .find(|(t, _)| Some(t) == canonical.as_ref())
                    .map(|(_, l)| l.clone());
                let (kind, usb) = match p.port_type {
                    tokio_serial::SerialPortType::UsbPort(u) => (
                        "usb",
                        Some(UsbDevice {
                            vendor_id: format!("{:04x}", u.vid),
                            product_id: format!("{:04x}", u.pid),
                            serial: u.serial_number,
                            manufacturer: u.manufacturer,
                            product: u.product,
                        }),
                    ),
                    tokio_serial::SerialPortType::PciPort => ("pci", None),
                    tokio_serial::SerialPortType::BluetoothPort => ("bluetooth", None),
                    tokio_serial::SerialPortType::Unknown => ("other", None),
                };
                out.serial.push(SerialPort {
                    path: p.port_name,
                    by_id,
                    kind,
                    usb,
                });
            }
        }
        Err(e) => out.problems.push(format!("serial ports: {e}")),
    }
    out.serial.sort_by(|a, b| a.path.cmp(&b.path));
    out.can = can_interfaces(Path::new("/sys/class/net"), &mut out.problems);
    out
}

/// ARPHRD_CAN, the link type of a CAN interface in `/sys/class/net/*/type`.
const ARPHRD_CAN: &str = "280";

fn can_interfaces(net: &Path, problems: &mut Vec<String>) -> Vec<CanInterface> {
    let Ok(entries) = std::fs::read_dir(net) else {
        return Vec::new();
    };
    let read = |p: PathBuf| std::fs::read_to_string(p).map(|s| s.trim().to_string());
    let mut v: Vec<CanInterface> = entries
        .filter_map(Result::ok)
        .filter(|e| read(e.path().join("type")).is_ok_and(|t| t == ARPHRD_CAN))
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let bitrate = match crate::can::socketcan::bitrate(&name) {
                Ok(b) => b,
                Err(err) => {
                    problems.push(format!("{name}: cannot read its bit rate: {err}"));
                    None
                }
            };
            CanInterface {
                state: read(e.path().join("operstate")).unwrap_or_else(|_| "unknown".into()),
                name,
                bitrate,
            }
        })
        .collect();
    v.sort_by(|a, b| a.name.cmp(&b.name));
    v
}

impl Ports {
    /// For a terminal.
    pub fn text(&self) -> String {
        use std::fmt::Write as _;
        let mut o = String::new();
        let _ = writeln!(o, "Serial ports ({}):", self.serial.len());
        for p in &self.serial {
            let _ = write!(o, "  {:<16} {}", p.path, p.kind);
            if let Some(u) = &p.usb {
                let _ = write!(o, " {}:{}", u.vendor_id, u.product_id);
                for s in [&u.manufacturer, &u.product].into_iter().flatten() {
                    let _ = write!(o, " {s}");
                }
                if let Some(s) = &u.serial {
                    let _ = write!(o, " (serial {s})");
                }
            }
            let _ = writeln!(o);
            if let Some(l) = &p.by_id {
                let _ = writeln!(o, "    configure as: port = \"{l}\"");
            }
        }
        let _ = writeln!(o, "CAN interfaces ({}):", self.can.len());
        for c in &self.can {
            let rate = c.bitrate.map_or_else(
                || "no bit rate (virtual or not configured)".into(),
                |b| format!("{b} bit/s"),
            );
            let _ = writeln!(o, "  {:<16} {:<8} {rate}", c.name, c.state);
        }
        if self.can.is_empty() {
            let _ = writeln!(
                o,
                "  (none: a USB SLCAN adapter is a serial port above; `can.transport = \"slcan\"`)"
            );
        }
        for p in &self.problems {
            let _ = writeln!(o, "warning: {p}");
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn can_interfaces_are_the_links_of_type_can() {
        let dir = tempfile::tempdir().unwrap();
        for (name, ty, state) in [
            ("can0", "280", "up"),
            ("eth0", "1", "up"),
            ("vcan9", "280\n", "unknown"),
        ] {
            let d = dir.path().join(name);
            std::fs::create_dir(&d).unwrap();
            std::fs::write(d.join("type"), ty).unwrap();
            std::fs::write(d.join("operstate"), state).unwrap();
        }
        let mut problems = Vec::new();
        let found = can_interfaces(dir.path(), &mut problems);
        let names: Vec<&str> = found.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["can0", "vcan9"]);
        assert_eq!(found[0].state, "up");
        // Not real interfaces here: their bit rate cannot be read, which is said, not hidden.
        assert_eq!(problems.len(), 2, "{problems:?}");
        assert!(found.iter().all(|c| c.bitrate.is_none()));
    }

    #[test]
    fn by_id_links_resolve_to_their_device() {
        let dir = tempfile::tempdir().unwrap();
        let dev = dir.path().join("ttyUSB7");
        std::fs::write(&dev, "").unwrap();
        let by_id = dir.path().join("by-id");
        std::fs::create_dir(&by_id).unwrap();
        std::os::unix::fs::symlink(&dev, by_id.join("usb-FTDI_X-if00-port0")).unwrap();
        let links = by_id_links(&by_id);
        assert_eq!(links.len(), 1);
        assert_eq!(links[0].0, std::fs::canonicalize(&dev).unwrap());
        assert!(links[0].1.ends_with("usb-FTDI_X-if00-port0"));
    }

    #[test]
    fn the_text_says_what_to_configure() {
        let p = Ports {
            serial: vec![SerialPort {
                path: "/dev/ttyUSB0".into(),
                by_id: Some("/dev/serial/by-id/usb-FTDI-if00".into()),
                kind: "usb",
                usb: Some(UsbDevice {
                    vendor_id: "0403".into(),
                    product_id: "6001".into(),
                    serial: Some("A1".into()),
                    manufacturer: Some("FTDI".into()),
                    product: None,
                }),
            }],
            can: vec![CanInterface {
                name: "can0".into(),
                state: "up".into(),
                bitrate: Some(1_000_000),
            }],
            problems: vec![],
        };
        let t = p.text();
        assert!(t.contains("0403:6001 FTDI (serial A1)"), "{t}");
        assert!(
            t.contains("port = \"/dev/serial/by-id/usb-FTDI-if00\""),
            "{t}"
        );
        assert!(t.contains("can0") && t.contains("1000000 bit/s"), "{t}");
    }
}
