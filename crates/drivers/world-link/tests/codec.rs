//! Every datagram survives the round trip bit for bit; damaged ones are refused with the reason.

use pbt_world::{ClutchRequest, ClutchState, MotorMode, Reading, Setpoint};
use pbt_world_link::codec::{MAX_DATAGRAM, MAX_TEXT};
use pbt_world_link::{decode, encode, Command, Datagram, LinkError, State};

fn command() -> Command {
    Command {
        module: 3,
        cycle: 123_456_789,
        clutch: ClutchRequest::Engage,
        setpoints: (0..5)
            .map(|i| Setpoint {
                mode: [
                    MotorMode::Off,
                    MotorMode::Position,
                    MotorMode::Velocity,
                    MotorMode::Torque,
                ][i % 4],
                position_rad: 0.1 * i as f64 - 1e-17,
                velocity_rad_s: -2.5,
                torque_nm: f64::MIN_POSITIVE,
                max_velocity_rad_s: 3.0,
                max_torque_nm: 40.0,
            })
            .collect(),
    }
}

fn state() -> State {
    State {
        module: 2,
        step: u64::MAX - 1,
        sim_time_ns: 42,
        clutch: ClutchState::Moving {
            engage: true,
            left_s: 0.0,
        },
        stopped: true,
        fault_flags: 1 << 12,
        motors: (0..6)
            .map(|i| Reading {
                position_rad: i as f64 * 0.3,
                velocity_rad_s: -0.5,
                torque_nm: 12.25,
                current_a: 1.5,
                temperature_c: 31.0,
                fault_flags: 1,
                enabled: i % 2 == 0,
            })
            .collect(),
        fault_text: "clutch cannot engage at θ=0.300 rad".into(),
    }
}

#[test]
fn every_kind_round_trips() {
    let mut buf = Vec::new();
    for d in [
        Datagram::Hello { module: 8 },
        Datagram::Command(command()),
        Datagram::State(state()),
    ] {
        encode(&d, &mut buf);
        assert!(buf.len() <= MAX_DATAGRAM, "{} bytes", buf.len());
        assert_eq!(decode(&buf).unwrap(), d);
    }
}

#[test]
fn a_long_text_is_cut_at_a_character_boundary() {
    let mut s = state();
    s.fault_text = "θ".repeat(40); // 80 bytes
    let mut buf = Vec::new();
    encode(&Datagram::State(s), &mut buf);
    let Datagram::State(back) = decode(&buf).unwrap() else {
        panic!()
    };
    assert!(back.fault_text.len() <= MAX_TEXT);
    assert_eq!(back.fault_text, "θ".repeat(31));
}

#[test]
fn damaged_datagrams_are_refused() {
    let mut buf = Vec::new();
    encode(&Datagram::Command(command()), &mut buf);
    assert!(matches!(
        decode(&buf[..buf.len() - 1]),
        Err(LinkError::Malformed("datagram too short"))
    ));
    let mut long = buf.clone();
    long.push(0);
    assert!(matches!(
        decode(&long),
        Err(LinkError::Malformed("trailing bytes"))
    ));
    let mut v = buf.clone();
    v[2] = 9;
    assert!(matches!(
        decode(&v),
        Err(LinkError::Version { got: 9, want: 1 })
    ));
    let mut k = buf.clone();
    k[3] = 77;
    assert!(matches!(
        decode(&k),
        Err(LinkError::Malformed("unknown datagram kind"))
    ));
    let mut m = buf;
    m[0] = b'X';
    assert!(decode(&m).is_err());
}

#[test]
fn a_state_decodes_in_place_like_a_fresh_one() {
    let mut buf = Vec::new();
    encode(&Datagram::State(state()), &mut buf);
    let mut out = state();
    out.motors.truncate(1);
    out.fault_text = "old".into();
    out.step = 0;
    assert!(pbt_world_link::codec::decode_state_into(&buf, &mut out).unwrap());
    assert_eq!(out, state());
    encode(&Datagram::Hello { module: 2 }, &mut buf);
    assert!(!pbt_world_link::codec::decode_state_into(&buf, &mut out).unwrap());
    assert_eq!(out, state(), "another kind leaves it as it was");
}
