//! Samples written to an MCAP file come back bit for bit, with their schemas and summary.

use pbt_mcap::{McapWriter, Recording, MESSAGE_ENCODING, SCHEMA_ENCODING};
use pbt_msgs::{plain_bytes, ArmKinematics, Event, EventKind, Header, Message, ModuleState};

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("pbt-mcap-{}-{name}.mcap", std::process::id()))
}

#[test]
fn samples_come_back_bit_for_bit_in_order_with_their_times() {
    let path = temp("roundtrip");
    let mut w = McapWriter::create(&path, "arm-x").unwrap();
    let m1 = w.channel::<ModuleState>("module/1/state").unwrap();
    let m2 = w.channel::<ModuleState>("module/2/state").unwrap();
    let kin = w.channel::<ArmKinematics>("kinematics").unwrap();
    let ev = w.channel::<Event>("events").unwrap();
    let mut written = Vec::new();
    for i in 1..=500u64 {
        let s = ModuleState {
            header: Header {
                sequence: i,
                stamp_ns: 1_000_000 * i,
            },
            module: 1,
            theta_rad: if i % 2 == 0 { -0.0 } else { f64::NAN },
            phi_rad: i as f64 * 1e-3,
            ..Default::default()
        };
        w.write(m1, &s, 1_000_000 * i + 50).unwrap();
        written.push(("module/1/state", plain_bytes(&s).unwrap().to_vec()));
        // Module 2 skips sequence 100..=102: three samples missing.
        if !(100..=102).contains(&i) {
            let s2 = ModuleState { module: 2, ..s };
            w.write(m2, &s2, 1_000_000 * i + 60).unwrap();
            written.push(("module/2/state", plain_bytes(&s2).unwrap().to_vec()));
        }
        if i % 10 == 0 {
            let mut k = ArmKinematics {
                header: Header {
                    sequence: i / 10,
                    stamp_ns: 1_000_000 * i,
                },
                n_joints: 4,
                ..Default::default()
            };
            k.q[3] = -1.5;
            w.write(kin, &k, 1_000_000 * i + 70).unwrap();
            written.push(("kinematics", plain_bytes(&k).unwrap().to_vec()));
        }
    }
    let e = Event::new(EventKind::Fault, "driver-2", "clutch did not engage");
    w.write(ev, &e, 600_000_000).unwrap();
    written.push(("events", plain_bytes(&e).unwrap().to_vec()));
    // A channel carries one type only.
    assert!(w.write(ev, &ModuleState::default(), 1).is_err());
    let summary = w.finish().unwrap();
    assert_eq!(summary.messages, written.len() as u64);
    assert_eq!(
        summary.payload_bytes,
        written.iter().map(|(_, b)| b.len() as u64).sum::<u64>()
    );
    assert!(summary.file_bytes > 0 && summary.file_bytes < summary.payload_bytes);

    let rec = Recording::open(&path).unwrap();
    let read: Vec<_> = rec.samples().map(|s| s.unwrap()).collect();
    assert_eq!(read.len(), written.len());
    for (r, (topic, bytes)) in read.iter().zip(&written) {
        assert_eq!(&r.topic, topic);
        assert_eq!(&r.data[..], &bytes[..]);
    }
    let first = &read[0];
    assert_eq!(first.type_name, ModuleState::TYPE_NAME);
    assert_eq!(
        (first.sequence, first.publish_time_ns, first.log_time_ns),
        (1, 1_000_000, 1_000_050)
    );
    let s: ModuleState = first.decode().unwrap();
    assert!(s.theta_rad.is_nan());
    let e = read[1].decode::<ArmKinematics>().unwrap_err().to_string();
    assert!(
        e.contains("carries pbt::ModuleState.v1, not pbt::ArmKinematics.v1"),
        "{e}"
    );

    let topics = rec.summary().unwrap();
    let t = |name: &str| topics.iter().find(|t| t.topic == name).unwrap();
    assert_eq!(t("module/1/state").messages, 500);
    assert_eq!(t("module/1/state").gaps, 0);
    assert_eq!(t("module/2/state").messages, 497);
    assert_eq!(t("module/2/state").gaps, 3);
    assert_eq!(t("kinematics").messages, 50);
    assert_eq!(t("kinematics").type_name, "pbt::ArmKinematics.v1");
    let rate = t("module/1/state").rate_hz();
    assert!((rate - 1000.0).abs() < 1e-6, "{rate}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_schema_describes_the_layout_and_the_channel_its_encoding() {
    let path = temp("schema");
    let mut w = McapWriter::create(&path, "arm-y").unwrap();
    let ch = w.channel::<ModuleState>("module/1/state").unwrap();
    w.write(ch, &ModuleState::default(), 5).unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let channel = summary.channels.values().next().unwrap();
    assert_eq!(channel.topic, "module/1/state");
    assert_eq!(channel.message_encoding, MESSAGE_ENCODING);
    let schema = channel.schema.as_ref().unwrap();
    assert_eq!(schema.name, "pbt::ModuleState.v1");
    assert_eq!(schema.encoding, SCHEMA_ENCODING);
    let v: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
    assert_eq!(v["size"], 304);
    let fields = v["fields"].as_array().unwrap();
    let theta = fields.iter().find(|f| f["name"] == "theta_rad").unwrap();
    let offset = theta["offset"].as_u64().unwrap() as usize;
    // The offset is where the value lies in the message's bytes.
    let s = ModuleState {
        theta_rad: 0.25,
        ..Default::default()
    };
    let raw = plain_bytes(&s).unwrap();
    assert_eq!(
        f64::from_le_bytes(raw[offset..offset + 8].try_into().unwrap()),
        0.25
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_damaged_file_is_an_error_naming_it() {
    let path = temp("damaged");
    std::fs::write(&path, b"not an mcap file at all").unwrap();
    let rec = Recording::open(&path).unwrap();
    let e = rec.summary().unwrap_err().to_string();
    assert!(e.contains(&path.display().to_string()), "{e}");
    std::fs::remove_file(&path).unwrap();
    let e = Recording::open(&path).unwrap_err().to_string();
    assert!(e.contains("No such file"), "{e}");
}
