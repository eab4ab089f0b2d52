//! Property tests of the track and airframe parsers (the airframe's too:
//! this crate reads both): no input panics. Arbitrary text is an error or
//! a value; a built-in track or airframe preset with any one number
//! replaced by any value (NaN, ±inf, huge, negative, zero) either loads
//! valid — the env is then built and stepped, or the model steps a hover,
//! to finite states — or is a typed error.

use glam::DVec3;
use proptest::prelude::*;
use quad_dynamics::{QuadModel, QuadParams};
use race_env::{EnvConfig, RaceVecEnv, StepBuffers, Track, VecEnv};

/// Paths of every numeric leaf of `v`, in order.
fn numeric_leaves(v: &toml::Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        toml::Value::Integer(_) | toml::Value::Float(_) => out.push(path.clone()),
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(i.to_string());
                numeric_leaves(x, path, out);
                path.pop();
            }
        }
        toml::Value::Table(t) => {
            for (k, x) in t {
                path.push(k.clone());
                numeric_leaves(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn leaf_mut<'a>(v: &'a mut toml::Value, path: &[String]) -> &'a mut toml::Value {
    path.iter().fold(v, |v, k| match v {
        toml::Value::Array(a) => &mut a[k.parse::<usize>().expect("index")],
        toml::Value::Table(t) => t.get_mut(k).expect("key"),
        _ => unreachable!("leaf paths only descend arrays and tables"),
    })
}

/// `toml_text` with its numeric leaf chosen by `pick` set to `value` (as
/// an integer when `as_int` and it fits), and that leaf's path.
fn with_one_number_replaced(
    toml_text: &str,
    pick: prop::sample::Index,
    value: f64,
    as_int: bool,
) -> (String, Vec<String>) {
    let mut v: toml::Value = toml::from_str(toml_text).expect("value");
    let mut leaves = Vec::new();
    numeric_leaves(&v, &mut Vec::new(), &mut leaves);
    let path = leaves[pick.index(leaves.len())].clone();
    *leaf_mut(&mut v, &path) = if as_int && value.is_finite() && value.abs() < 9e18 {
        toml::Value::Integer(value as i64)
    } else {
        toml::Value::Float(value)
    };
    (toml::to_string(&v).expect("serialise"), path)
}

fn interesting_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-1.0),
        Just(1e300),
        Just(-1e300),
        Just(1e-300),
        any::<f64>(),
        -100.0..100.0f64,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,400}") {
        let _ = Track::from_toml_str(&text);
    }

    #[test]
    fn any_number_of_a_track_replaced_loads_valid_or_errors(
        track in prop_oneof![Just("circle"), Just("figure8"), Just("splits")],
        pick in any::<prop::sample::Index>(),
        value in interesting_f64(),
        as_int in any::<bool>(),
    ) {
        let base = Track::load(track).expect("built-in");
        let (text, path) = with_one_number_replaced(&base.to_toml_string().expect("toml"), pick, value, as_int);
        if let Ok(t) = Track::from_toml_str(&text) {
            prop_assert!(t.validate().is_ok());
            let mut cfg = EnvConfig::for_track(t);
            cfg.max_episode_s = 1.0;
            if let Ok(mut env) = RaceVecEnv::new(cfg, 2, 0) {
                let mut buf = StepBuffers::new(env.num_envs(), env.obs_dim());
                env.reset(&mut buf.obs).expect("reset");
                let actions = vec![0.0f32; 2 * env.action_dim()];
                for _ in 0..5 {
                    env.step(&actions, &mut buf).expect("step");
                    prop_assert!(buf.obs.iter().all(|x| x.is_finite()), "{path:?} = {value}");
                }
            }
        }
    }

    #[test]
    fn arbitrary_airframe_text_never_panics(text in ".{0,400}") {
        let _ = QuadParams::from_toml_str(&text);
    }

    #[test]
    fn any_number_of_a_preset_replaced_validates_or_errors(
        preset in 0usize..3,
        pick in any::<prop::sample::Index>(),
        value in interesting_f64(),
        as_int in any::<bool>(),
    ) {
        let base = [QuadParams::agile_flight(), QuadParams::cpc(), QuadParams::flightmare()][preset].clone();
        let (text, path) = with_one_number_replaced(&base.to_toml_string().expect("toml"), pick, value, as_int);
        if let Ok(p) = QuadParams::from_toml_str(&text)
            && let Ok(model) = QuadModel::new(p)
        {
            let mut s = model.hover_state(DVec3::new(0.0, 0.0, 5.0), 0.0);
            if model.step(&mut s, &model.hover_command(), 0.02).is_ok() {
                prop_assert!(s.to_vector().iter().all(|x| x.is_finite()), "{path:?} = {value}");
            }
        }
    }
}
