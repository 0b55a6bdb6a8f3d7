//! Writes the synthetic benchmark and test maps as map_server files, so the offline
//! `wheelchair-planner plan` command can be run on them:
//! `cargo run -p wheelchair-planner --example synthetic_maps -- OUT_DIR`.

use wheelchair_planner::synthetic;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| ".".into()));
    std::fs::create_dir_all(&dir)?;
    synthetic::office(400, 400, 3).save_yaml(dir.join("office_400x400.yaml"))?;
    synthetic::office(1200, 1000, 3).save_yaml(dir.join("office_1200x1000.yaml"))?;
    synthetic::maze(8, 8, 20, 2, 7).save_yaml(dir.join("maze_8x8.yaml"))?;
    synthetic::corridor(620, 20).save_yaml(dir.join("corridor_620x20.yaml"))?;
    println!("wrote maps to {}", dir.display());
    Ok(())
}
