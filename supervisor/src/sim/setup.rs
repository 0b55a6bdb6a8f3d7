//! Setting up a simulated mission: the command line's numbers and `--set` overrides, the plan
//! (world, start, goal, named places, all checked against the world map before anything
//! starts) and the run's config file.

use super::*;

/// Parses one `--set SECTION.KEY=VALUE` into its key path and TOML value.
pub fn parse_override(text: &str) -> Result<(Vec<String>, toml::Value), UsageError> {
    let bad = |why: &str| UsageError(format!("--set {text}: {why} (expected SECTION.KEY=VALUE)"));
    let (key, value) = text.split_once('=').ok_or_else(|| bad("no '='"))?;
    let path: Vec<String> = key
        .trim()
        .split('.')
        .map(|k| k.trim().to_string())
        .collect();
    if path.len() < 2 || path.iter().any(|k| k.is_empty()) {
        return Err(bad("the key needs a section and a name"));
    }
    let value = value.trim();
    if value.is_empty() {
        return Err(bad("empty value"));
    }
    // A TOML value parses as the right side of an assignment; anything else is a bare string.
    let parsed = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"));
    let value = match parsed {
        Some(toml::Value::Float(f)) if !f.is_finite() => return Err(bad("not a finite number")),
        Some(v) => v,
        None if value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./:".contains(c)) =>
        {
            toml::Value::String(value.to_string())
        }
        None => return Err(bad("the value is not valid TOML")),
    };
    Ok((path, value))
}

/// Parses `X,Y[,THETA]` with finite numbers.
pub fn parse_numbers(what: &str, text: &str, n: usize) -> Result<Vec<f64>, UsageError> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            UsageError(format!(
                "--{what} {text:?}: expected {n} comma-separated numbers"
            ))
        })?;
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        return Err(UsageError(format!(
            "--{what} {text:?}: expected {n} finite comma-separated numbers"
        )));
    }
    Ok(v)
}

pub(super) struct Plan {
    pub(super) world: PathBuf,
    pub(super) start: [f64; 3],
    pub(super) goal: [f64; 2],
    /// Distance of the controlled point P_l ahead of the axle, m (d + L of the controller).
    pub(super) lookahead: f64,
}

pub(super) fn plan(args: &SimArgs, run_dir: &Path) -> anyhow::Result<Plan> {
    let (world, default_start, default_goal) = match &args.world {
        Some(w) => {
            let w = std::fs::canonicalize(w)
                .map_err(|e| UsageError(format!("--world {}: {e}", w.display())))?;
            (w, None, None)
        }
        None => {
            std::fs::write(run_dir.join("flat.pgm"), FLAT_PGM)?;
            std::fs::write(run_dir.join("flat.yaml"), FLAT_YAML)?;
            (run_dir.join("flat.yaml"), Some(FLAT_START), Some(FLAT_GOAL))
        }
    };
    let start = match &args.start {
        Some(s) => {
            let v = parse_numbers("start", s, 3)?;
            [v[0], v[1], v[2]]
        }
        None => default_start
            .ok_or_else(|| UsageError("--start X,Y,THETA is needed with --world".into()))?,
    };
    let places = args
        .places
        .as_deref()
        .map(|f| {
            destination::load_places(Some(f)).map_err(|e| UsageError(format!("--places: {e}")))
        })
        .transpose()?;
    let goal = match &args.goal {
        Some(s) if s.contains(',') => {
            let v = parse_numbers("goal", s, 2)?;
            [v[0], v[1]]
        }
        Some(name) => {
            let places = places.as_ref().ok_or_else(|| {
                UsageError(format!(
                    "--goal {name}: a place name needs --places FILE (or give X,Y)"
                ))
            })?;
            let p = places
                .get(name)
                .map_err(|e| UsageError(format!("--goal: {e}")))?;
            [p.x, p.y]
        }
        // Interactive runs send no goal of their own: the goals come from the console.
        None if args.interactive => default_goal.unwrap_or([start[0], start[1]]),
        None => {
            default_goal.ok_or_else(|| UsageError("--goal X,Y is needed with --world".into()))?
        }
    };
    // Check both against the world before starting anything.
    let map = GridMap::load_yaml(&world).map_err(|e| UsageError(format!("--world: {e}")))?;
    // The mapper publishes the world as its grid: a map beyond the message's capacity is
    // refused here, by name, rather than by the mapper after everything has started.
    map.check_capacity()
        .map_err(|e| UsageError(format!("--world {}: {e}", world.display())))?;
    for (what, x, y) in [("start", start[0], start[1]), ("goal", goal[0], goal[1])] {
        let (i, j) = map
            .cell_of(x, y)
            .ok_or_else(|| UsageError(format!("--{what} ({x}, {y}) is outside the world map")))?;
        if !GridMap::is_free_value(map.get(i, j)) {
            return Err(UsageError(format!(
                "--{what} ({x}, {y}) is not on free floor in the world map"
            ))
            .into());
        }
    }
    if let Some(k) = &args.keepout_mask {
        let keepout = shared_types::masks::KeepoutMask::load(k)
            .map_err(|e| UsageError(format!("--keepout-mask: {e}")))?;
        for (what, x, y) in [("start", start[0], start[1]), ("goal", goal[0], goal[1])] {
            if keepout.contains(x, y) {
                return Err(UsageError(format!(
                    "--{what} ({x}, {y}) lies in a keepout zone of {}",
                    k.display()
                ))
                .into());
            }
        }
    }
    if let Some(m) = &args.speed_mask {
        GridMap::load_yaml(m).map_err(|e| UsageError(format!("--speed-mask: {e}")))?;
    }
    let cfg: toml::Table = SIM_TOML.parse().context("embedded sim.toml")?;
    let controller = cfg.get("controller");
    let num = |t: Option<&toml::Value>, k: &str, d: f64| {
        t.and_then(|t| t.get(k))
            .and_then(|v| v.as_float())
            .unwrap_or(d)
    };
    if let Some(places) = &places {
        // The planner's dilation, as the run will use it (a `--set` override included).
        let mut radius = num(cfg.get("planner"), "robot_radius_m", 0.20);
        for o in &args.overrides {
            if let Ok((key, value)) = parse_override(o) {
                if key == ["planner", "robot_radius_m"] {
                    radius = value.as_float().unwrap_or(radius);
                }
            }
        }
        let problems = places.check(&map, radius);
        if !problems.is_empty() {
            let lines: Vec<String> = problems.into_iter().map(|p| p.message).collect();
            return Err(UsageError(format!("--places: {}", lines.join("; "))).into());
        }
    }
    let chair = controller.and_then(|c| c.get("chair"));
    let lookahead = num(chair, "com_offset_m", 0.12) + num(controller, "lookahead_l_m", 0.15);
    Ok(Plan {
        world,
        start,
        goal,
        lookahead,
    })
}

/// Sets `path` (sections, then the key) in `cfg` to `v`, creating missing sections. Err: the
/// dotted prefix of `path` that is a plain value where a section would have to be.
pub(super) fn set_key(cfg: &mut toml::Table, path: &[&str], v: toml::Value) -> Result<(), String> {
    let (key, sections) = path.split_last().expect("a key");
    let mut t = cfg;
    for (depth, k) in sections.iter().enumerate() {
        t = match t
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
        {
            toml::Value::Table(inner) => inner,
            _ => return Err(path[..=depth].join(".")),
        };
    }
    t.insert(key.to_string(), v);
    Ok(())
}

/// Writes the run's config: the embedded simulation config with the world and start filled in,
/// and the console's address and places file when given.
pub(super) fn write_config(
    plan: &Plan,
    run_dir: &Path,
    console: Option<&str>,
    places: Option<&Path>,
    overrides: &[(Vec<String>, toml::Value)],
) -> anyhow::Result<PathBuf> {
    let mut cfg: toml::Table = SIM_TOML.parse().context("embedded sim.toml")?;
    let world = plan.world.to_string_lossy().to_string();
    let start = toml::Value::Array(plan.start.iter().map(|&v| toml::Value::Float(v)).collect());
    let set = |cfg: &mut toml::Table, path: &[&str], v: toml::Value| {
        set_key(cfg, path, v)
            .map_err(|at| anyhow::anyhow!("embedded sim.toml: {at} is a value, not a section"))
    };
    set(
        &mut cfg,
        &["world", "map"],
        toml::Value::String(world.clone()),
    )?;
    set(&mut cfg, &["world", "start"], start.clone())?;
    set(
        &mut cfg,
        &["sensor", "sim", "map"],
        toml::Value::String(world.clone()),
    )?;
    // The mapper keeps the world as its prior and adds live obstacles; the localizer tracks
    // in it from the known start (the laser sits where the simulated sensor mounts it).
    set(
        &mut cfg,
        &["mapper", "mode"],
        toml::Value::String("navigation".into()),
    )?;
    set(
        &mut cfg,
        &["mapper", "prior_map"],
        toml::Value::String(world.clone()),
    )?;
    set(&mut cfg, &["localizer", "map"], toml::Value::String(world))?;
    set(&mut cfg, &["localizer", "initial_pose"], start)?;
    // Replayed logs recorded from this simulation (CARMEN FLASER lines of its URG-04LX scans)
    // come back with the same geometry: 682 beams over 682 steps of 0.3515625 degrees, 5.6 m.
    set(
        &mut cfg,
        &["sensor", "replay", "carmen_fov_deg"],
        toml::Value::Float(682.0 * 360.0 / 1024.0),
    )?;
    set(
        &mut cfg,
        &["sensor", "replay", "carmen_range_max_m"],
        toml::Value::Float(5.6),
    )?;
    // This run's own state file: a restarted localizer continues from its last pose carried
    // forward by the odometry, never from another run's.
    set(
        &mut cfg,
        &["localizer", "state_file"],
        toml::Value::String(run_dir.join(LOCALIZER_STATE_FILE).display().to_string()),
    )?;
    // The chair's body is judged as a 0.25 m disc around the axle; the planner keeps 0.30 m
    // (plus its half-cell safety margin) from walls and the controller's obstacle corridor is
    // the body's width, so normal tracking errors of a few centimetres never touch a wall.
    set(
        &mut cfg,
        &["world", "footprint_radius_m"],
        toml::Value::Float(0.25),
    )?;
    set(
        &mut cfg,
        &["planner", "robot_radius_m"],
        toml::Value::Float(0.30),
    )?;
    set(
        &mut cfg,
        &["controller", "chair_half_width_m"],
        toml::Value::Float(0.25),
    )?;
    // Live obstacles only from hits within 2.5 m: far, grazing beams along a wall carry the
    // laser's 3 % range noise sideways and would paint phantom obstacles across a hall.
    set(
        &mut cfg,
        &["mapper", "max_hit_range_m"],
        toml::Value::Float(3.0),
    )?;
    // Hits scattered around the known walls by the laser's 3 % range noise are the walls, not
    // new obstacles: painted in (with the occupied lobe of two standard deviations before each
    // hit, 0.24 m at 2 m) they thicken every wall and pillar and close doorways. The
    // controller's obstacle stop still sees every raw hit.
    set(
        &mut cfg,
        &["mapper", "prior_explains_m"],
        toml::Value::Float(0.3),
    )?;
    // Passers-by and the laser's noise lower the scan fit in a lived-in flat; only a poor fit
    // for a sustained stretch should count as lost.
    set(
        &mut cfg,
        &["localizer", "lost_fit_min"],
        toml::Value::Float(0.3),
    )?;
    if let Some(addr) = console {
        set(
            &mut cfg,
            &["console", "listen"],
            toml::Value::String(addr.to_string()),
        )?;
        set(
            &mut cfg,
            &["launch", "console", "enabled"],
            toml::Value::Boolean(true),
        )?;
    }
    // The console offers the places as the rider's buttons; the run config lives in the run
    // dir, so the path is made absolute.
    if let Some(places) = places {
        let places = std::fs::canonicalize(places)
            .with_context(|| format!("--places {}", places.display()))?;
        set(
            &mut cfg,
            &["console", "places"],
            toml::Value::String(places.display().to_string()),
        )?;
    }
    for (key, value) in overrides {
        let path: Vec<&str> = key.iter().map(String::as_str).collect();
        set_key(&mut cfg, &path, value.clone()).map_err(|at| {
            UsageError(format!(
                "--set {}: {at} is a value, not a section",
                key.join(".")
            ))
        })?;
    }
    let path = run_dir.join("sim.toml");
    std::fs::write(&path, toml::to_string_pretty(&cfg)?)?;
    Ok(path)
}
