//! `pbt dxl`: Dynamixel Protocol 2.0 from the command line — decode and encode packets, and
//! serve simulated X-series servos on a pseudo-terminal that any Dynamixel client (ROBOTIS' SDK
//! included) opens like a USB adapter.

#![allow(unsafe_code)] // the pseudo-terminal and the signal handler are libc calls
use anyhow::{bail, Context, Result};
use pbt_dynamixel_protocol::sim::{SimBus, SimServo};
use pbt_dynamixel_protocol::{control_table::model, decode, encode, Id, Instruction, Packet};
use pbt_plugin_dynamixel::world::WorldCoupling;
use pbt_serial_line::{open_pty, serve_pty, SerialLine};
use pbt_world::ClutchRequest;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// A flag SIGINT and SIGTERM raise, so that the served terminal's link is removed on the way out.
fn stop_on_signals() -> &'static AtomicBool {
    let handler: extern "C" fn(libc::c_int) = on_signal;
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        libc::signal(libc::SIGTERM, handler as libc::sighandler_t);
    }
    &STOP
}

/// `pbt dxl …`.
#[derive(Debug, clap::Subcommand)]
pub enum DxlCommand {
    /// Decode packets given as hex (spaces allowed), one after another.
    Decode {
        /// The bytes, e.g. `FF FF FD 00 01 03 00 01 19 4E`.
        #[arg(required = true)]
        hex: Vec<String>,
    },
    /// Encode an instruction packet (stuffing and CRC included) and print it as hex.
    Encode {
        /// `ping`, `read ADDRESS LENGTH`, `write ADDRESS BYTE…`, `action` or `reboot`.
        #[arg(required = true)]
        what: Vec<String>,
        /// The servo (254: broadcast).
        #[arg(long, default_value_t = 1)]
        id: u8,
    },
    /// Find the servos on a port: a broadcast PING at each of the usual baud rates.
    Scan {
        /// The serial port (a U2D2's /dev/ttyUSB0, or `pbt dxl sim`'s link).
        #[arg(long)]
        port: PathBuf,
        /// Baud rates to try. By default, 57 600, 115 200, 1, 2, 3 and 4 Mbit/s.
        #[arg(long, value_delimiter = ',')]
        baud: Option<Vec<u32>>,
    },
    /// Read a control-table item (by address or by name, e.g. `present_position`).
    Read {
        #[command(flatten)]
        servo: ServoArgs,
        /// Address or item name.
        item: String,
    },
    /// Write a control-table item (by address or by name) and print the servo's answer.
    Write {
        #[command(flatten)]
        servo: ServoArgs,
        /// Address or item name.
        item: String,
        /// The raw value.
        #[arg(allow_hyphen_values = true)]
        value: i64,
    },
    /// Serve simulated servos (factory defaults: IDs 1…N, 57 600 baud) on a pseudo-terminal
    /// linked at `--port-link`, until Ctrl-C.
    Sim {
        /// Where the terminal's path is linked (e.g. /tmp/ttyDXL).
        #[arg(long)]
        port_link: PathBuf,
        /// How many servos, IDs 1…N.
        #[arg(long, default_value_t = 1)]
        servos: u8,
        /// `xm430-w350` or `xl430-w250`.
        #[arg(long, default_value = "xm430-w350")]
        model: String,
        /// Stop after this many seconds (tests).
        #[arg(long)]
        seconds: Option<f64>,
        /// Let the world process of this arm move the servos (as its module `--module`).
        #[arg(long)]
        namespace: Option<String>,
        /// The world's socket, when not the arm's (`<arm root>/world.sock`).
        #[arg(long)]
        world_socket: Option<PathBuf>,
        /// Which module of the world the servos are (their IDs 1…N its motors in order).
        #[arg(long, default_value_t = 1)]
        module: u16,
    },
}

/// One servo on a serial port.
#[derive(Debug, clap::Args)]
pub struct ServoArgs {
    /// The serial port (a U2D2's /dev/ttyUSB0, or `pbt dxl sim`'s link).
    #[arg(long)]
    port: PathBuf,
    /// Baud rate.
    #[arg(long, default_value_t = 57_600)]
    baud: u32,
    /// The servo.
    #[arg(long, default_value_t = 1)]
    id: u8,
}

/// Runs `pbt dxl`.
pub fn dxl(c: &DxlCommand) -> Result<std::process::ExitCode> {
    match c {
        DxlCommand::Decode { hex } => {
            let bytes = parse_hex(&hex.join(" "))?;
            let mut at = 0;
            while at < bytes.len() {
                let (p, n) = decode(&bytes[at..])
                    .with_context(|| format!("at byte {at} of {}", bytes.len()))?;
                println!("{}", describe(&p));
                at += n;
            }
        }
        DxlCommand::Encode { what, id } => {
            let id = Id::new(*id)?;
            let num = |s: &String| -> Result<u16> {
                let v = match s.strip_prefix("0x") {
                    Some(h) => u16::from_str_radix(h, 16),
                    None => s.parse(),
                };
                v.with_context(|| format!("{s:?} is not a number"))
            };
            let instruction = match what[0].as_str() {
                "ping" => Instruction::Ping,
                "action" => Instruction::Action,
                "reboot" => Instruction::Reboot,
                "read" if what.len() == 3 => Instruction::Read {
                    address: num(&what[1])?,
                    length: num(&what[2])?,
                },
                "write" if what.len() >= 3 => Instruction::Write {
                    address: num(&what[1])?,
                    data: what[2..]
                        .iter()
                        .map(|b| num(b).and_then(|v| u8::try_from(v).context("a byte is 0–255")))
                        .collect::<Result<_>>()?,
                },
                other => bail!(
                    "{other:?}: use `ping`, `read ADDRESS LENGTH`, `write ADDRESS BYTE…`, `action` or `reboot`"
                ),
            };
            let b = encode(&Packet::Instruction { id, instruction });
            println!("{}", to_hex(&b));
        }
        DxlCommand::Sim {
            port_link,
            servos,
            model,
            seconds,
            namespace,
            world_socket,
            module,
        } => {
            let world = match (world_socket, namespace) {
                (Some(p), _) => Some(p.clone()),
                (None, Some(ns)) => Some(pbt_world_link::socket_path(&pbt_ipc::arm_root(
                    &pbt_msgs::Namespace::new(ns)?,
                ))),
                (None, None) => None,
            };
            sim(
                port_link,
                *servos,
                model,
                *seconds,
                world.map(|w| (w, *module)),
            )?
        }
        DxlCommand::Scan { port, baud } => {
            let bauds = baud.clone().unwrap_or_else(|| {
                vec![57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000]
            });
            let mut found = 0;
            for b in bauds {
                let mut p = Serial::open(port, b)?;
                let answers = p.ask(
                    &Packet::Instruction {
                        id: pbt_dynamixel_protocol::BROADCAST,
                        instruction: Instruction::Ping,
                    },
                    253,
                )?;
                for a in answers {
                    if let Packet::Status { id, params, .. } = a {
                        let model = params
                            .get(..2)
                            .map_or(0, |m| u16::from_le_bytes([m[0], m[1]]));
                        let name = match model {
                            model::XM430_W350 => "XM430-W350",
                            model::XL430_W250 => "XL430-W250",
                            _ => "?",
                        };
                        println!(
                            "{b} baud: ID {} model {model} ({name}) firmware {}",
                            id.get(),
                            params.get(2).copied().unwrap_or(0)
                        );
                        found += 1;
                    }
                }
            }
            if found == 0 {
                bail!("no servo answered on {}", port.display());
            }
        }
        DxlCommand::Read { servo, item } => {
            let (mut p, id) = (Serial::open(&servo.port, servo.baud)?, &servo.id);
            let (m, it) = item_of(&mut p, *id, item)?;
            let answer = p.ask_one(
                *id,
                Instruction::Read {
                    address: it.address,
                    length: u16::from(it.size),
                },
            )?;
            let raw = it.raw(&answer).context("a short answer")?;
            println!(
                "ID {id} ({m}) {} = {raw}{}",
                it.name,
                if it.unit.is_empty() {
                    String::new()
                } else {
                    format!(" ({:.4} {})", it.to_unit(raw), it.unit)
                }
            );
        }
        DxlCommand::Write { servo, item, value } => {
            let (mut p, id) = (Serial::open(&servo.port, servo.baud)?, &servo.id);
            let (_, it) = item_of(&mut p, *id, item)?;
            let data = it
                .bytes(*value)
                .with_context(|| format!("{value} does not fit {} ({} bytes)", it.name, it.size))?;
            p.ask_one(
                *id,
                Instruction::Write {
                    address: it.address,
                    data,
                },
            )?;
            println!("ID {id} {} ← {value}: ok", it.name);
        }
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// The servo's model and the control-table item `name` (an address or a name, `_` for space).
fn item_of(
    p: &mut Serial,
    id: u8,
    name: &str,
) -> Result<(u16, pbt_dynamixel_protocol::control_table::Item)> {
    let m = p.ask_one(id, Instruction::Ping)?;
    let model_number = u16::from_le_bytes([m[0], m[1]]);
    let table = pbt_dynamixel_protocol::control_table::table(model_number)
        .with_context(|| format!("model {model_number} is not an XM430-W350 or XL430-W250"))?;
    let wanted = name.replace('_', " ");
    let item = match name.parse::<u16>() {
        Ok(a) => table.iter().find(|i| i.address == a),
        Err(_) => table.iter().find(|i| i.name.eq_ignore_ascii_case(&wanted)),
    };
    let item = item.copied().with_context(|| {
        format!(
            "model {model_number} has no item {name:?} (see pbt_dynamixel_protocol::control_table)"
        )
    })?;
    Ok((model_number, item))
}

/// A serial line at a baud rate, for the request-answer exchanges of the CLI.
struct Serial {
    line: SerialLine,
    decoder: pbt_dynamixel_protocol::Decoder,
}

impl Serial {
    fn open(path: &std::path::Path, baud: u32) -> Result<Serial> {
        let line = SerialLine::open(&path.display().to_string(), baud)?;
        Ok(Serial {
            line,
            decoder: pbt_dynamixel_protocol::Decoder::new(),
        })
    }

    /// Sends `p` and collects up to `most` status packets until the line is quiet for 20 ms.
    fn ask(&mut self, p: &Packet, most: usize) -> Result<Vec<Packet>> {
        self.line.send(&encode(p))?;
        let mut out = Vec::new();
        let mut buf = Vec::with_capacity(1024);
        let mut quiet_since = Instant::now();
        while out.len() < most && quiet_since.elapsed() < Duration::from_millis(20) {
            buf.clear();
            if self.line.receive(&mut buf)? > 0 {
                quiet_since = Instant::now();
                self.decoder.push(&buf);
                while let Some(r) = self.decoder.next_packet() {
                    if let Ok(s @ Packet::Status { .. }) = r {
                        out.push(s);
                    }
                }
            } else {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        Ok(out)
    }

    /// One servo's answer to `instruction`: its parameters, or its error as an error.
    fn ask_one(&mut self, id: u8, instruction: Instruction) -> Result<Vec<u8>> {
        let name = instruction.name();
        let answers = self.ask(
            &Packet::Instruction {
                id: Id::new(id)?,
                instruction,
            },
            1,
        )?;
        match answers.into_iter().next() {
            Some(Packet::Status { error, params, .. }) if error.kind.is_none() => Ok(params),
            Some(Packet::Status { error, .. }) => bail!(
                "ID {id} answered {name} with {:?}{}",
                error.kind,
                if error.alert {
                    " (hardware alert: read Hardware Error Status, 70)"
                } else {
                    ""
                }
            ),
            _ => bail!("ID {id} did not answer {name} within 20 ms"),
        }
    }
}

fn parse_hex(s: &str) -> Result<Vec<u8>> {
    let digits: String = s.chars().filter(|c| !c.is_whitespace()).collect();
    if digits.len() % 2 != 0 {
        bail!("an odd number of hex digits");
    }
    (0..digits.len() / 2)
        .map(|i| {
            u8::from_str_radix(&digits[2 * i..2 * i + 2], 16)
                .with_context(|| format!("{:?} is not hex", &digits[2 * i..2 * i + 2]))
        })
        .collect()
}

fn to_hex(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("{x:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn describe(p: &Packet) -> String {
    match p {
        Packet::Instruction { id, instruction } => {
            format!("instruction to {}: {instruction:?}", id.get())
        }
        Packet::Status { id, error, params } => format!(
            "status from {}: error {:?}{}, params [{}]",
            id.get(),
            error.kind,
            if error.alert { " (alert)" } else { "" },
            to_hex(params)
        ),
    }
}

/// A pseudo-terminal's master and its slave's path.
fn sim(
    link: &PathBuf,
    servos: u8,
    model_name: &str,
    seconds: Option<f64>,
    world: Option<(PathBuf, u16)>,
) -> Result<()> {
    let m = match model_name.to_ascii_lowercase().as_str() {
        "xm430-w350" => model::XM430_W350,
        "xl430-w250" => model::XL430_W250,
        other => bail!("model {other:?}: xm430-w350 or xl430-w250"),
    };
    if servos == 0 || servos > 252 {
        bail!("--servos must be 1–252");
    }
    let mut bus = SimBus::new();
    for i in 1..=servos {
        bus.add(SimServo::new(m, Id::new(i)?, 2048).expect("a known model"));
    }
    // With a world, its physics moves the servos (module `k`'s motors, IDs 1…N in order).
    let mut coupling = match &world {
        Some((socket, k)) => {
            let ids = (1..=servos).map(|id| (id, 1.0, 2048)).collect();
            Some(
                WorldCoupling::attach(socket, *k, ids, &mut bus)
                    .map_err(|e| anyhow::anyhow!("{}", e.message))?
                    .with_context(|| format!("no world answered at {}", socket.display()))?,
            )
        }
        None => None,
    };
    let (master, path) = open_pty()?;
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&path, link)
        .with_context(|| format!("linking {} to {}", link.display(), path.display()))?;
    println!(
        "pbt dxl sim: {servos} {model_name} servo(s), IDs 1–{servos}, on {} (linked at {}){}",
        path.display(),
        link.display(),
        match &world {
            Some((s, k)) => format!(", moved by the world at {} as module {k}", s.display()),
            None => String::new(),
        }
    );
    let stop = stop_on_signals();
    let started = Instant::now();
    let mut last = Instant::now();
    let mut scratch = [0u8; 4096];
    let mut cycle = 0u64;
    let result = loop {
        if stop.load(Ordering::Relaxed)
            || seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s)
        {
            break Ok(());
        }
        let mut pfd = libc::pollfd {
            fd: master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd of ours; waits at most 1 ms for a client's bytes.
        unsafe { libc::poll(&mut pfd, 1, 1) };
        let now = Instant::now();
        match coupling.as_mut() {
            Some(w) if now.duration_since(last) >= Duration::from_millis(1) => {
                cycle += 1;
                let stepped = w
                    .read(pbt_msgs::monotonic_ns(), &mut bus)
                    .and_then(|()| w.write(cycle, ClutchRequest::Keep, &mut bus));
                if let Err(e) = stepped {
                    break Err(anyhow::anyhow!("{}", e.message));
                }
                last = now;
            }
            Some(_) => {}
            None => {
                bus.advance(now.duration_since(last).as_secs_f64());
                last = now;
            }
        }
        if let Err(e) = serve_pty(&master, |b| bus.receive(b), &mut scratch) {
            break Err(anyhow::Error::from(e).context("serving the pseudo-terminal"));
        }
    };
    let _ = std::fs::remove_file(link);
    println!("pbt dxl sim: {} instruction packet(s) handled", bus.handled);
    result
}
