//! The deploy artefacts against the built binaries: every service that implements
//! `check-config` accepts the deployed launch configs, and `deploy/install.sh` stages the
//! binaries, configs, unit and rules, keeping an edited config on a second install.

use wheelchair_tests::supervisor::{real_services, ALL};
use wheelchair_tests::{bin_dir, cannot_check, deploy_dir};

#[test]
fn every_built_service_accepts_the_deploy_configs() {
    let dir = deploy_dir().join("config");
    let services = real_services();
    println!("services with check-config: {services:?}");
    for file in ["robot.toml", "sim.toml"] {
        let path = dir.join(file);
        for svc in &services {
            let out = std::process::Command::new(bin_dir().join(format!("wheelchair-{svc}")))
                .args(["check-config", "--config"])
                .arg(&path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "wheelchair-{svc} check-config {file}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}

#[test]
fn install_sh_stages_binaries_configs_unit_and_rules() {
    let missing: Vec<_> = ALL
        .iter()
        .chain(["console"].iter())
        .filter(|s| !bin_dir().join(format!("wheelchair-{s}")).exists())
        .collect();
    if !missing.is_empty() {
        cannot_check(
            "install_sh_stages_binaries_configs_unit_and_rules",
            &format!("binaries not built for {missing:?} (cargo build --workspace --bins)"),
        );
        return;
    }
    let stage = tempfile::tempdir().unwrap();
    let script = deploy_dir().join("install.sh");
    let install = || {
        std::process::Command::new("sh")
            .arg(&script)
            .arg("--bin-dir")
            .arg(bin_dir())
            .env("DESTDIR", stage.path())
            .output()
            .unwrap()
    };
    let out = install();
    let log = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "install.sh failed: {log}");
    for f in [
        "usr/local/bin/wheelchair",
        "usr/local/bin/wheelchair-sensor",
        "etc/wheelchair/config/robot.toml",
        "etc/wheelchair/config/sim.toml",
        "etc/wheelchair/worlds/flat.yaml",
        "etc/systemd/system/wheelchair.service",
        "etc/udev/rules.d/99-wheelchair.rules",
        "usr/lib/sysusers.d/wheelchair.conf",
        "usr/local/share/doc/wheelchair/README.md",
        "etc/profile.d/wheelchair.sh",
    ] {
        assert!(stage.path().join(f).exists(), "{f} not installed: {log}");
    }
    assert!(!stage.path().join("usr/local/bin/wheelchair-probe").exists());
    // A second install keeps an edited robot.toml and writes the new one beside it.
    let robot = stage.path().join("etc/wheelchair/config/robot.toml");
    std::fs::write(&robot, "# edited on the robot\n[launch]\n").unwrap();
    let out = install();
    assert!(out.status.success());
    assert_eq!(
        std::fs::read_to_string(&robot).unwrap(),
        "# edited on the robot\n[launch]\n"
    );
    assert!(stage
        .path()
        .join("etc/wheelchair/config/robot.toml.new")
        .exists());
}
