//! Tracks: the built-ins survive a TOML round trip, the files shipped in
//! the crate's `tracks/` are exactly the built-ins, and every bad-track case
//! (fewer than two gates, non-finite numbers, a gate outside the world box,
//! a start touching a gate frame, zero laps) is a typed error naming the
//! field.

use race_env::{RaceError, Track};

#[test]
fn built_ins_round_trip_and_match_the_shipped_files() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tracks");
    for name in Track::BUILT_IN {
        let t = Track::built_in(name).unwrap();
        t.validate().unwrap();
        let back = Track::from_toml_str(&t.to_toml_string().unwrap()).unwrap();
        assert_eq!(t, back, "{name}");
        let file = Track::from_toml_file(dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(
            file, t,
            "{name}: tracks/{name}.toml differs from the built-in"
        );
    }
}

fn field_of(e: RaceError) -> String {
    match e {
        RaceError::InvalidTrack { field, .. } => field,
        other => panic!("expected InvalidTrack, got {other}"),
    }
}

#[test]
fn bad_tracks_are_rejected_with_the_field_named() {
    let mut t = Track::circle();
    t.gates.truncate(1);
    assert_eq!(field_of(t.validate().unwrap_err()), "gates");

    let mut t = Track::circle();
    t.gates[2].position_m[1] = f32::NAN;
    assert_eq!(field_of(t.validate().unwrap_err()), "gates[2]");

    let mut t = Track::splits();
    t.gates[4].position_m[2] = 0.5; // frame below the floor
    assert_eq!(field_of(t.validate().unwrap_err()), "gates[4]");

    let mut t = Track::figure8();
    t.gates[0].position_m[0] = 40.0;
    assert_eq!(field_of(t.validate().unwrap_err()), "gates[0]");

    let mut t = Track::circle();
    let g = t.gates[1].position_m;
    t.start.position_m = [g[0], g[1], g[2] + 0.87]; // on the top bar
    assert_eq!(field_of(t.validate().unwrap_err()), "start");

    let mut t = Track::circle();
    t.laps = 0;
    assert_eq!(field_of(t.validate().unwrap_err()), "laps");

    let e = Track::from_toml_str(&format!("name = \"x\"\ngates = []\n{START}{WORLD}")).unwrap_err();
    assert!(matches!(e, RaceError::InvalidTrack { .. }), "{e}");
    let e = Track::from_toml_str("this is not toml").unwrap_err();
    assert!(matches!(e, RaceError::Toml { .. }));
    assert!(matches!(
        Track::built_in("monaco"),
        Err(RaceError::UnknownTrack { .. })
    ));
    // A name that is neither built in nor a file lists the built-in names.
    let e = Track::load("nosuch").unwrap_err();
    assert!(matches!(e, RaceError::UnknownTrack { .. }), "{e}");
    assert!(e.to_string().contains("circle, figure8, splits"), "{e}");
    // A missing `.toml` path is still an I/O error naming the file.
    let e = Track::load("/nonexistent/track.toml").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/track.toml"), "{e}");
}

const START: &str = "[start]\nposition_m = [0.0, 0.0, 1.0]\n";
const WORLD: &str = "[world_box]\nmin_m = [-10.0, -10.0, 0.0]\nmax_m = [10.0, 10.0, 5.0]\n";
const GATES: &str =
    "[[gates]]\nposition_m = [3.0, 0.0, 1.5]\n[[gates]]\nposition_m = [6.0, 0.0, 1.5]\n";

/// A missing required field is a parse error naming it, never a silent
/// zero or default.
#[test]
fn a_missing_gate_position_start_position_or_world_box_is_an_error_naming_it() {
    let ok = format!("name = \"x\"\n{GATES}{START}{WORLD}");
    let t = Track::from_toml_str(&ok).unwrap();
    assert_eq!(
        t.gates[1].opening_m, 1.5,
        "other gate fields keep their defaults"
    );
    for (text, field) in [
        (
            format!(
                "name = \"x\"\n[[gates]]\nyaw_deg = 0.0\n[[gates]]\nposition_m = [6.0, 0.0, 1.5]\n{START}{WORLD}"
            ),
            "position_m",
        ),
        (
            format!("name = \"x\"\n{GATES}[start]\nyaw_deg = 0.0\n{WORLD}"),
            "position_m",
        ),
        (format!("name = \"x\"\n{GATES}{START}"), "world_box"),
        (
            format!("name = \"x\"\n{GATES}{START}[world_box]\nmax_m = [10.0, 10.0, 5.0]\n"),
            "min_m",
        ),
    ] {
        let e = Track::from_toml_str(&text).unwrap_err();
        assert!(
            matches!(&e, RaceError::Toml { message, .. } if message.contains(field)),
            "{field}: {e}"
        );
    }
}
