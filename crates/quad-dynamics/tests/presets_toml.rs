//! TOML round trip: every preset serialises to TOML and parses back equal,
//! and the airframe files shipped in the crate's `airframes/` are exactly the
//! presets, so a user editing a file starts from the documented values.

use quad_dynamics::QuadParams;

#[test]
fn presets_round_trip_through_toml() {
    for name in QuadParams::PRESETS {
        let p = QuadParams::preset(name).unwrap();
        let text = p.to_toml_string().unwrap();
        let back = QuadParams::from_toml_str(&text).unwrap();
        assert_eq!(p, back, "{name}");
    }
}

#[test]
fn shipped_airframe_files_match_the_presets() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("airframes");
    for name in QuadParams::PRESETS {
        let file = QuadParams::from_toml_file(dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(file, QuadParams::preset(name).unwrap(), "{name}");
    }
}

#[test]
fn partial_file_takes_defaults_and_unknown_fields_are_rejected() {
    let p = QuadParams::from_toml_str("mass_kg = 0.9\n").unwrap();
    assert_eq!(p.mass_kg, 0.9);
    assert_eq!(p.kappa_m, QuadParams::agile_flight().kappa_m);
    let err = QuadParams::from_toml_str("mas_kg = 0.9\n").unwrap_err();
    assert!(err.to_string().contains("mas_kg"), "{err}");
}
