//! Parameter exploration on the Intel log (not a test): map from the even scans with the
//! mapper's builder, evaluation on the odd scans, config as TOML in `TUNE`; `SAVE=path.yaml`
//! also writes the map for `wheelchair-localizer eval`.

use shared_types::carmen::read_flaser;
use wheelchair_localizer::eval::{evaluate, EvalOptions, ScanSelection};
use wheelchair_localizer::LocalizerConfig;

const LOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/intel-corrected.log.gz"
);

fn main() {
    let text = std::env::var("TUNE").unwrap_or_default();
    let cfg: LocalizerConfig = toml::from_str(&text).expect("TUNE is a [localizer] TOML body");
    let records = read_flaser(std::path::Path::new(LOG)).unwrap();
    let even: Vec<_> = records.iter().step_by(2).cloned().collect();
    let mapper = wheelchair_mapper::build::build_from_records(
        &even,
        &wheelchair_mapper::MapperConfig::default(),
    );
    let map = mapper.map().view().clone();
    if let Ok(p) = std::env::var("SAVE") {
        map.save_yaml(&p).unwrap();
    }
    let log = read_flaser(std::path::Path::new(LOG)).unwrap();
    let global = std::env::var("GLOBAL").is_ok();
    for seed in 1..=std::env::var("SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1u64)
    {
        let opts = EvalOptions {
            scans: ScanSelection::Odd,
            odom_noise: [0.02; 4],
            seed,
            global,
        };
        let r = evaluate(map.clone(), &log, &cfg, &opts).unwrap();
        println!("{}", serde_json::to_string(&r).unwrap());
    }
}
