//! Scene files: the reference scenes carry the conventions' numbers, every shape parses, and
//! errors name file, line and field.

use pbt_scene::{parse, reference, Aabb, ConfigError, Shape, REFERENCE_SCENES};
use std::path::Path;

fn boxes(scene: &pbt_scene::Scene) -> Vec<(&str, [f64; 3], [f64; 3])> {
    scene
        .objects
        .iter()
        .map(|o| match &o.shape {
            Shape::Box(b) => (o.name.as_str(), b.lo.into(), b.hi.into()),
            other => panic!("{} is a {}, not a box", o.name, other.kind()),
        })
        .collect()
}

/// The numbers of shared/CONVENTIONS.md "Reference scenes", typed in from the text.
#[test]
fn reference_scenes_match_the_conventions() {
    assert!(reference("free").unwrap().objects.is_empty());

    let tunnel = reference("tunnel").unwrap();
    assert_eq!(
        boxes(&tunnel),
        vec![
            ("floor", [-1.0, -1.0, -0.5], [1.0, 1.0, -0.035]),
            ("wall +y", [-1.0, 0.08, -0.035], [1.0, 0.5, 0.7]),
            ("wall -y", [-1.0, -0.5, -0.035], [1.0, -0.08, 0.7]),
            ("ceiling", [-1.0, -0.5, 0.50], [1.0, 0.5, 0.7]),
        ]
    );
    let table = reference("table").unwrap();
    assert_eq!(
        boxes(&table),
        vec![
            ("table", [-1.0, -1.0, -0.5], [1.0, 1.0, -0.035]),
            ("front wall", [0.18, -0.25, -0.035], [0.24, 0.25, 0.30]),
            ("block", [-0.30, 0.12, -0.035], [-0.12, 0.30, 0.22]),
            ("post", [-0.06, -0.30, -0.035], [0.06, -0.18, 0.40]),
            ("shelf", [-0.35, -0.35, 0.55], [0.05, 0.35, 0.60]),
        ]
    );
    for s in [&tunnel, &table, &reference("free").unwrap()] {
        assert_eq!(s.capsule_radius, Some(0.03), "{}", s.name);
    }

    let hollow = [
        ("floor", [-2.0, -2.0, -0.5], [2.0, 2.0, -0.065]),
        ("near wall", [0.35, -0.15, -0.065], [0.36, 0.15, 0.20]),
        ("top", [0.35, -0.15, 0.19], [0.60, 0.15, 0.20]),
        ("side -y", [0.35, -0.15, -0.065], [0.60, -0.14, 0.20]),
        ("side +y", [0.35, 0.14, -0.065], [0.60, 0.15, 0.20]),
    ];
    let open = reference("cavity_open").unwrap();
    assert_eq!(boxes(&open), hollow.to_vec());
    let compact = reference("cavity_compact").unwrap();
    let mut with_back = hollow.to_vec();
    with_back.push(("back block", [0.66, -0.5, -0.065], [0.71, 0.5, 0.20]));
    assert_eq!(boxes(&compact), with_back);
    for s in [&open, &compact] {
        assert_eq!(s.capsule_radius, None, "{}: the unit's own radius", s.name);
        let cavity = s.region("cavity").unwrap();
        assert_eq!(
            cavity.boxes,
            vec![Aabb::new([0.36, -0.14, -0.065], [0.60, 0.14, 0.19])]
        );
    }
    // Focused sampling's UR5 poses, spread (0.1, 0.1, 0.1, 0.2, 0.2, π).
    let spread = [0.1, 0.1, 0.1, 0.2, 0.2, std::f64::consts::PI].to_vec();
    for s in [&open, &compact] {
        let names: Vec<&str> = s.nominals.iter().map(|n| n.name.as_str()).collect();
        assert_eq!(names, ["over_gap", "over_gap_tilted", "into_mouth"]);
        assert!(s.nominals.iter().all(|n| n.spread == spread));
        assert_eq!(
            s.nominal("into_mouth").unwrap().q,
            [0.1681, -2.3055, -1.2559, -2.7218, 1.7389, 0.0]
        );
    }
    // The gap before the opening is 6 cm: back block starts at 0.66, the box ends at 0.60.
    let back = compact.object("back block").unwrap().shape.bounding_box();
    assert!((back.lo.x - 0.60 - 0.06).abs() < 1e-12);
}

/// Region rules of the conventions, checked on points just inside and outside each boundary.
#[test]
fn reference_regions_follow_the_rules() {
    let tunnel = reference("tunnel").unwrap();
    let deep = tunnel.region("deep").unwrap();
    let passage = tunnel.region("passage").unwrap();
    for (x, inside) in [
        (0.25, true),
        (0.2499, false),
        (-0.25, true),
        (-0.2499, false),
        (0.9, true),
        (0.0, false),
    ] {
        for (y, z) in [(0.0, 0.0), (0.3, 0.6), (-5.0, -5.0)] {
            assert_eq!(deep.contains(&[x, y, z].into()), inside, "deep at x = {x}");
        }
    }
    for (p, inside) in [
        ([0.05, 0.0, 0.40], true),
        ([-0.05, 0.3, 0.45], true),
        ([0.0501, 0.0, 0.45], false),
        ([0.0, 0.0, 0.3999], false),
        ([0.0, 0.0, 3.0], true),
    ] {
        assert_eq!(passage.contains(&p.into()), inside, "passage at {p:?}");
    }

    let table = reference("table").unwrap();
    let beyond = table.region("beyond wall").unwrap();
    let low = table.region("beyond wall, low").unwrap();
    for (p, in_beyond, in_low) in [
        ([0.24, 0.25, -0.035], true, true),
        ([0.3, 0.0, 0.40], true, true),
        ([0.3, 0.0, 0.41], true, false),
        ([0.2399, 0.0, 0.1], false, false),
        ([0.3, 0.2501, 0.1], false, false),
        ([0.3, -0.25, 0.1], true, true),
        ([0.3, 0.0, -0.036], false, false),
        ([2.0, 0.0, 5.0], true, false),
    ] {
        assert_eq!(
            beyond.contains(&p.into()),
            in_beyond,
            "beyond wall at {p:?}"
        );
        assert_eq!(low.contains(&p.into()), in_low, "beyond wall, low at {p:?}");
    }
}

/// The shipped files are what `reference` returns (the CLI reads paths, other tools names).
#[test]
fn shipped_files_load_from_disk() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../configs/scenes");
    for (name, _) in REFERENCE_SCENES {
        let path = dir.join(format!("{name}.toml"));
        let mut from_disk = pbt_scene::load(&path).unwrap();
        assert_eq!(from_disk.source.as_deref(), Some(path.as_path()));
        from_disk.source = None;
        assert_eq!(from_disk, reference(name).unwrap(), "{name}");
        assert_eq!(from_disk.name, name);
    }
    let e = reference("nowhere").unwrap_err().to_string();
    assert!(e.contains("nowhere") && e.contains("cavity_open"), "{e}");
}

#[test]
fn every_shape_parses() {
    let s = parse(
        r#"
        [[object]]
        name = "posed"
        posed_box = { center = [1, 2, 3], half_extents = [0.1, 0.2, 0.3], rpy = [0, 0, 1.5707963267948966] }
        [[object]]
        name = "ball"
        sphere = { center = [0, 0, 1], radius = 0.5 }
        [[object]]
        name = "pill"
        capsule = { a = [0, 0, 0], b = [0, 0, 1], radius = 0.1 }
        [[object]]
        name = "can"
        cylinder = { a = [0, 0, 0], b = [1, 0, 0], radius = 0.2 }
        [[object]]
        name = "tetra"
        hull = { points = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]] }
        "#,
        "shapes.toml",
    )
    .unwrap();
    assert_eq!(s.name, "shapes");
    // A quarter turn about z swaps the x and y extents of the posed box.
    let b = s.object("posed").unwrap().shape.bounding_box();
    let expect = Aabb::new([0.8, 1.9, 2.7], [1.2, 2.1, 3.3]);
    assert!((b.lo - expect.lo).norm() < 1e-12 && (b.hi - expect.hi).norm() < 1e-12);
    // A cylinder along x: its caps are discs of radius 0.2 in y and z.
    let c = s.object("can").unwrap().shape.bounding_box();
    assert_eq!(c, Aabb::new([0.0, -0.2, -0.2], [1.0, 0.2, 0.2]));
    assert_eq!(
        s.object("tetra").unwrap().shape.bounding_box(),
        Aabb::new([0.0; 3], [1.0; 3])
    );
    let Shape::Capsule { radius, .. } = s.object("pill").unwrap().shape else {
        panic!("pill is a capsule");
    };
    assert_eq!(radius, 0.1);
}

/// (file text, line, field, a phrase of the reason)
fn expect_error(text: &str, line: usize, field: &str, phrase: &str) {
    let e = parse(text, "scenes/bad.toml").unwrap_err();
    let (got_line, got_field) = match &e {
        ConfigError::Syntax { line, field, .. } => (Some(*line), field.clone()),
        ConfigError::Invalid { line, field, .. } => (*line, Some(field.clone())),
        other => panic!("unexpected {other:?}"),
    };
    let msg = e.to_string();
    assert_eq!(got_line, Some(line), "{msg}");
    assert_eq!(got_field.as_deref(), Some(field), "{msg}");
    assert!(msg.starts_with("scenes/bad.toml:"), "{msg}");
    assert!(msg.contains(phrase), "`{phrase}` not in: {msg}");
}

#[test]
fn errors_name_file_line_and_field() {
    expect_error(
        "[[object]]\nname = \"b\"\nmass = -0.5\nsphere = { center = [0, 0, 0], radius = 1 }\n",
        3,
        "object \"b\".mass",
        "positive mass",
    );
    expect_error(
        "[[object]]\nname = \"w\"\nbox = { lo = [0, 0, 1], hi = [1, 1, 0] }\n",
        3,
        "box",
        "z runs from 1 to 0",
    );
    expect_error(
        "[[object]]\nname = \"w\"\nbox = { lo = [0, 0, 0], hi = [1, 1, inf] }\n",
        3,
        "object \"w\".box",
        "must be bounded",
    );
    expect_error(
        "[[object]]\nname = \"w\"\nbox = { lo = [0, 0, 0], top = [1, 1, 1] }\n",
        3,
        "top",
        "unknown field",
    );
    expect_error(
        "name = \"s\"\n\n[[object]]\nname = \"ball\"\nsphere = { center = [0, 0, 0], radius = -1 }\n",
        5,
        "sphere",
        "radius",
    );
    expect_error(
        "[[object]]\nname = \"a\"\nsphere = { center = [0, 0, 0], radius = 1 }\n\
         [[object]]\nname = \"a\"\nsphere = { center = [1, 0, 0], radius = 1 }\n",
        5,
        "object.name",
        "another object",
    );
    expect_error(
        "[[object]]\nname = \"two\"\nsphere = { center = [0, 0, 0], radius = 1 }\n\
         capsule = { a = [0, 0, 0], b = [1, 0, 0], radius = 1 }\n",
        1,
        "object \"two\"",
        "exactly one shape",
    );
    expect_error(
        "[[object]]\nname = \"flat\"\nhull = { points = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]] }\n",
        3,
        "hull",
        "do not span a volume",
    );
    expect_error(
        "[[region]]\nname = \"r\"\nbox = { lo = [0, 0, 0], x = [0, 1] }\n",
        3,
        "box",
        "not both",
    );
    expect_error("capsule_radius = 0\n", 1, "capsule_radius", "positive");
    expect_error(
        "\n[[nominal]]\nname = \"n\"\nq = [0, 1]\nspread = [0.1]\n",
        2,
        "nominal \"n\"",
        "one spread per joint",
    );
    expect_error(
        "[[nominal]]\nname = \"n\"\nq = [0]\nspread = [-1]\n",
        1,
        "nominal \"n\"",
        "≥ 0",
    );
}
