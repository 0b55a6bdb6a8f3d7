//! Unit tests of `wheelchair sim`: the `--set` overrides and the config they edit.

use super::*;

#[test]
fn overrides_parse_toml_values_and_bare_words() {
    let (k, v) = parse_override("sensor.sim.noise_fraction=0.01").unwrap();
    assert_eq!(k, ["sensor", "sim", "noise_fraction"]);
    assert_eq!(v, toml::Value::Float(0.01));
    let (_, v) = parse_override("mapper.mode = navigation").unwrap();
    assert_eq!(v, toml::Value::String("navigation".into()));
    let (_, v) = parse_override("world.start=[1.0, -2.0, 0.5]").unwrap();
    assert_eq!(v.as_array().map(|a| a.len()), Some(3));
    let (_, v) = parse_override("launch.console.enabled=true").unwrap();
    assert_eq!(v, toml::Value::Boolean(true));
}

#[test]
fn set_key_creates_sections_and_names_a_value_in_a_section_s_place() {
    let mut cfg: toml::Table = "[world]\nmap = \"a.yaml\"\n".parse().unwrap();
    set_key(
        &mut cfg,
        &["sensor", "sim", "noise"],
        toml::Value::Float(0.1),
    )
    .unwrap();
    assert_eq!(cfg["sensor"]["sim"]["noise"].as_float(), Some(0.1));
    set_key(&mut cfg, &["world", "map"], toml::Value::String("b".into())).unwrap();
    assert_eq!(cfg["world"]["map"].as_str(), Some("b"));
    let e = set_key(&mut cfg, &["world", "map", "x"], toml::Value::Integer(1)).unwrap_err();
    assert_eq!(e, "world.map");
    // Nothing was written for the refused key.
    assert_eq!(cfg["world"]["map"].as_str(), Some("b"));
}

#[test]
fn malformed_overrides_name_what_is_wrong() {
    for (text, why) in [
        ("noise_fraction=0.01", "section"),
        ("sensor.sim.noise_fraction", "no '='"),
        ("sensor..x=1", "section"),
        ("sensor.x=", "empty"),
        ("sensor.x=nan", "finite"),
        ("sensor.x=[1,", "not valid TOML"),
    ] {
        let e = parse_override(text).unwrap_err().to_string();
        assert!(e.contains(why) && e.contains(text), "{text}: {e}");
    }
}
