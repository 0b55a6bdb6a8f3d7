use super::image::parse_netpbm;
use super::*;
use crate::msg::{cell_from_probability, CELL_MAX};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/data")
        .join(name)
}

#[test]
fn tb3_map_loads_with_its_documented_geometry() {
    let m = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
    assert_eq!((m.width, m.height), (384, 384));
    assert_eq!(m.resolution, 0.05);
    assert_eq!((m.origin_x, m.origin_y), (-10.0, -10.0));
    let occ = m
        .cells
        .iter()
        .filter(|&&v| GridMap::is_occupied_value(v))
        .count();
    let free = m
        .cells
        .iter()
        .filter(|&&v| GridMap::is_free_value(v))
        .count();
    let unknown = m.cells.iter().filter(|&&v| v == CELL_UNKNOWN).count();
    assert_eq!(occ + free + unknown, 384 * 384);
    // A house: some walls, a good deal of floor, and unknown space around it.
    assert!(
        occ > 500 && free > 5_000 && unknown > 100_000,
        "{occ} {free} {unknown}"
    );
}

#[test]
fn save_then_load_keeps_every_cell_class_and_the_geometry() {
    let m = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
    let dir = std::env::temp_dir().join(format!("wc-map-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("copy.yaml");
    m.save_yaml(&out).unwrap();
    let back = GridMap::load_yaml(&out).unwrap();
    assert_eq!(back, m);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn image_row_zero_is_the_top_of_the_map() {
    let dir = std::env::temp_dir().join(format!("wc-map-flip-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 2 x 2: top-left black (occupied), everything else white (free).
    std::fs::write(dir.join("m.pgm"), b"P5\n2 2\n255\n\x00\xfe\xfe\xfe").unwrap();
    std::fs::write(
        dir.join("m.yaml"),
        "image: m.pgm\nresolution: 1.0\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    let m = GridMap::load_yaml(dir.join("m.yaml")).unwrap();
    assert!(
        GridMap::is_occupied_value(m.get(0, 1)),
        "top-left is (0, height-1)"
    );
    assert!(GridMap::is_free_value(m.get(0, 0)));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_yaml_names_the_file_and_key() {
    let dir = std::env::temp_dir().join(format!("wc-map-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.yaml");
    std::fs::write(&p, "image: x.pgm\nresolution: abc\norigin: [0, 0, 0]\n").unwrap();
    let e = GridMap::load_yaml(&p).unwrap_err().to_string();
    assert!(e.contains("bad.yaml") && e.contains("resolution"), "{e}");
    std::fs::write(&p, "image: x.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n").unwrap();
    let e = GridMap::load_yaml(&p).unwrap_err().to_string();
    assert!(e.contains("x.pgm"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    let e = GridMap::load_yaml("/nonexistent/map.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/map.yaml"), "{e}");
}

#[test]
fn garbage_images_are_errors_not_panics() {
    let p = Path::new("x.pgm");
    for bytes in [
        &b""[..],
        b"P5",
        b"P5\n2 2\n255\n\x00",
        b"P6\n1 1\n255\n\x00",
        b"P5\n-1 2\n255\n",
    ] {
        assert!(parse_netpbm(p, bytes).is_err());
    }
}

#[test]
fn a_pixel_above_maxval_and_thresholds_outside_0_1_are_refused() {
    let p = Path::new("x.pgm");
    // A wall drawn as 300 in a maxval-255 file would read as white (free) if clamped.
    let e = parse_netpbm(p, b"P2\n2 1\n255\n0 300\n").unwrap_err();
    assert!(
        e.to_string().contains("pixel value 300 above maxval 255"),
        "{e}"
    );
    let e = parse_netpbm(p, b"P5\n1 1\n100\n\xc8").unwrap_err();
    assert!(e.to_string().contains("above maxval 100"), "{e}");
    assert!(parse_netpbm(p, b"P2\n2 1\n255\n0 255\n").is_ok());
    let y = Path::new("m.yaml");
    let head = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n";
    for (tail, key) in [
        (
            "occupied_thresh: 2.0\nfree_thresh: 0.196\n",
            "occupied_thresh",
        ),
        ("occupied_thresh: 0.65\nfree_thresh: -0.1\n", "free_thresh"),
        ("occupied_thresh: 0.3\nfree_thresh: 0.5\n", "free_thresh"),
    ] {
        let e = MapMeta::parse(y, &format!("{head}{tail}"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{tail}: {e}");
    }
    // nav2's speed masks use the whole range.
    assert!(MapMeta::parse(
        y,
        &format!("{head}occupied_thresh: 1.0\nfree_thresh: 0.0\n")
    )
    .is_ok());
}

#[test]
fn a_save_commits_the_image_and_yaml_pair_with_the_yaml_and_removes_older_images() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("live.yaml");
    let images = || {
        let mut v: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".pgm"))
            .collect();
        v.sort();
        v
    };
    let mut a = GridMap::unknown(4, 3, 0.05, 1.0, 2.0);
    a.cells[0] = 0;
    a.save_yaml(&yaml).unwrap();
    let first = images();
    assert_eq!(first.len(), 1, "{first:?}");
    assert!(is_saved_image(&first[0], "live"), "{first:?}");
    // The map grew (another size and origin): a new image, the YAML names it, the old
    // image is gone.
    let b = GridMap::unknown(6, 5, 0.05, 0.5, 1.5);
    b.save_yaml(&yaml).unwrap();
    let second = images();
    assert_eq!(second.len(), 1, "{second:?}");
    assert_ne!(second, first);
    assert_eq!(GridMap::load_yaml(&yaml).unwrap(), b);
    // A crash after the image and before the YAML: the old pair still loads whole.
    std::fs::write(dir.path().join("live.0badcafe.pgm"), b"P5\n1 1\n255\n\x00").unwrap();
    assert_eq!(GridMap::load_yaml(&yaml).unwrap(), b);
    // A file of the user's that is not one of ours stays.
    std::fs::write(dir.path().join("live.pgm"), b"mine").unwrap();
    a.save_yaml(&yaml).unwrap();
    assert!(dir.path().join("live.pgm").exists());
    assert!(!dir.path().join("live.0badcafe.pgm").exists());
    assert_eq!(GridMap::load_yaml(&yaml).unwrap(), a);
}

#[test]
fn message_round_trip() {
    let m = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
    let mut msg: Box<OccupancyGrid> = bytemuck::zeroed_box();
    m.write_into(&mut msg).unwrap();
    assert_eq!(GridMap::from_msg(&msg).unwrap(), m);
    // A message claiming more cells than it holds, or a broken geometry, is refused.
    for (w, h, res) in [
        (4096, 4096, 0.05),
        (0, 10, 0.05),
        (10, 10, f64::NAN),
        (10, 10, -1.0),
    ] {
        msg.width = w;
        msg.height = h;
        msg.resolution = res;
        let e = GridMap::from_msg(&msg).expect_err("refused");
        assert!(
            matches!(e, MapError::BadMessage(_)),
            "{w} x {h} at {res}: {e}"
        );
    }
    // A 0 x 0 grid is a blank start, told apart from a malformed one.
    (msg.width, msg.height, msg.resolution) = (0, 0, 0.05);
    assert!(matches!(GridMap::from_msg(&msg), Err(MapError::Empty)));
    let big = GridMap::unknown(4096, 10, 0.05, 0.0, 0.0);
    assert!(big.write_into(&mut msg).is_err());
}

/// Writes a PNG of `colour` and `depth` (`data` row-major, row 0 at the top, 16-bit samples
/// big-endian) with the png crate.
fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    colour: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(colour);
    enc.set_depth(depth);
    let mut writer = enc.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
}

/// A trinary YAML for `image` at 1 m per cell, origin (0, 0), with `extra` lines appended.
fn yaml_for(dir: &Path, image: &str, extra: &str) -> PathBuf {
    let p = dir.join("m.yaml");
    std::fs::write(
        &p,
        format!("image: {image}\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\n{extra}"),
    )
    .unwrap();
    p
}

/// The cell classes of image row 0 (the top of the map), left to right: `#` occupied, `.`
/// free, `?` unknown, `s` a scale value between the two.
fn top_row(m: &GridMap) -> String {
    (0..m.width)
        .map(|i| match m.get(i, m.height - 1) {
            v if v == CELL_UNKNOWN => '?',
            v if GridMap::is_occupied_value(v) => '#',
            v if GridMap::is_free_value(v) => '.',
            _ => 's',
        })
        .collect()
}

#[test]
fn a_png_map_with_a_block_style_commented_yaml_and_a_quoted_image_name_loads() {
    let dir = tempfile::tempdir().unwrap();
    // 3 x 2, image row 0 (top): wall, floor, unknown; row 1: floor, floor, wall.
    write_png(
        &dir.path().join("office map.png"),
        3,
        2,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0, 254, 205, 254, 254, 0],
    );
    let yaml = dir.path().join("office.yaml");
    std::fs::write(
        &yaml,
        "# saved by a drawing program, edited by hand\n\
         image: \"office map.png\"   # quoted: the name has a space\n\
         mode: 'trinary'\n\
         resolution: 0.05\n\
         origin:\n  - -10.0\n  - -7   # an integer\n  - 0.0\n\
         negate: 0\n\
         occupied_thresh: 0.65\n\
         free_thresh: 0.196\n\
         saved_by: {tool: gimp, version: [2, 10]}   # unknown keys are ignored\n",
    )
    .unwrap();
    let m = GridMap::load_yaml(&yaml).unwrap();
    assert_eq!((m.width, m.height, m.resolution), (3, 2, 0.05));
    assert_eq!((m.origin_x, m.origin_y), (-10.0, -7.0));
    assert_eq!(top_row(&m), "#.?");
    assert!(GridMap::is_free_value(m.get(0, 0)) && GridMap::is_occupied_value(m.get(2, 0)));
}

#[test]
fn the_image_format_is_told_by_content_not_by_the_file_name() {
    let dir = tempfile::tempdir().unwrap();
    // A PNG named .pgm and a PGM named .png.
    write_png(
        &dir.path().join("a.pgm"),
        2,
        1,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0, 254],
    );
    let m = GridMap::load_yaml(yaml_for(dir.path(), "a.pgm", "")).unwrap();
    assert_eq!(top_row(&m), "#.");
    std::fs::write(dir.path().join("b.png"), b"P5\n2 1\n255\n\xfe\x00").unwrap();
    let m = GridMap::load_yaml(yaml_for(dir.path(), "b.png", "")).unwrap();
    assert_eq!(top_row(&m), ".#");
    // ASCII PGM and a binary colour PPM (mean of the channels: red alone is 85, a wall).
    std::fs::write(dir.path().join("c"), b"P2\n# gimp\n3 1\n15\n0 15 12\n").unwrap();
    let m = GridMap::load_yaml(yaml_for(dir.path(), "c", "")).unwrap();
    assert_eq!(top_row(&m), "#.?");
    std::fs::write(
        dir.path().join("d"),
        b"P6\n2 1\n255\n\xff\x00\x00\xfe\xfe\xfe",
    )
    .unwrap();
    let m = GridMap::load_yaml(yaml_for(dir.path(), "d", "")).unwrap();
    assert_eq!(top_row(&m), "#.");
    std::fs::write(dir.path().join("e.bmp"), b"BM\x00\x00").unwrap();
    let e = GridMap::load_yaml(yaml_for(dir.path(), "e.bmp", ""))
        .unwrap_err()
        .to_string();
    assert!(e.contains("e.bmp") && e.contains("not P5"), "{e}");
}

#[test]
fn rgb_pngs_read_the_mean_of_the_colour_channels() {
    let dir = tempfile::tempdir().unwrap();
    // Red (mean 85: p 0.67), light grey, map_saver's unknown 205, yellow (mean 170: p 0.33).
    write_png(
        &dir.path().join("rgb.png"),
        4,
        1,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &[255, 0, 0, 254, 254, 254, 205, 205, 205, 255, 255, 0],
    );
    let m = GridMap::load_yaml(yaml_for(dir.path(), "rgb.png", "")).unwrap();
    assert_eq!(top_row(&m), "#.??");
    // Negated: dark is free, bright is a wall.
    std::fs::write(
        dir.path().join("n.yaml"),
        "image: rgb.png\nresolution: 1\norigin: [0, 0, 0]\nnegate: 1\n",
    )
    .unwrap();
    let m = GridMap::load_yaml(dir.path().join("n.yaml")).unwrap();
    assert_eq!(top_row(&m), "?###");
}

#[test]
fn rgba_and_grey_alpha_pngs_never_read_unknown_grey_as_free() {
    let dir = tempfile::tempdir().unwrap();
    // Opaque black, opaque white, opaque 205, transparent black, transparent white.
    let rgba = [
        0, 0, 0, 255, 255, 255, 255, 255, 205, 205, 205, 255, 0, 0, 0, 0, 255, 255, 255, 0,
    ];
    write_png(
        &dir.path().join("rgba.png"),
        5,
        1,
        png::ColorType::Rgba,
        png::BitDepth::Eight,
        &rgba,
    );
    // Trinary reads the colour and ignores opacity, except that a fully transparent pixel is
    // unknown: opaque 205 stays unknown (map_server would read (3 * 205 + 255) / 4 = 217.5,
    // free), transparent black and white are unknown.
    let m = GridMap::load_yaml(yaml_for(dir.path(), "rgba.png", "")).unwrap();
    assert_eq!(top_row(&m), "#.???");
    // Scale: any pixel that is not fully opaque is unknown; opaque ones by their colour.
    let m = GridMap::load_yaml(yaml_for(dir.path(), "rgba.png", "mode: scale\n")).unwrap();
    assert_eq!(top_row(&m), "#.s??");
    assert_eq!(m.get(2, 0), cell_from_probability(50.0 / 255.0));
    // Raw ignores alpha: the colour's mean is the value.
    let m = GridMap::load_yaml(yaml_for(dir.path(), "rgba.png", "mode: raw\n")).unwrap();
    assert_eq!(m.get(0, 0), 0);
    assert_eq!(m.get(3, 0), 0);
    assert_eq!(m.get(1, 0), CELL_UNKNOWN);
    // Grey + alpha counts the grey for red, green and blue alike.
    write_png(
        &dir.path().join("ga.png"),
        3,
        1,
        png::ColorType::GrayscaleAlpha,
        png::BitDepth::Eight,
        &[0, 255, 205, 255, 254, 128],
    );
    let m = GridMap::load_yaml(yaml_for(dir.path(), "ga.png", "")).unwrap();
    // Opaque 205 unknown; half-transparent 254 by its colour (p 0.004, free).
    assert_eq!(top_row(&m), "#?.");
    let m = GridMap::load_yaml(yaml_for(dir.path(), "ga.png", "mode: scale\n")).unwrap();
    assert_eq!(top_row(&m), "#s?");
}

#[test]
fn sixteen_bit_grey_pngs_keep_their_precision() {
    let dir = tempfile::tempdir().unwrap();
    // 0 (wall), 65535 (floor), 205 * 257 (unknown), 50 * 257 (raw 50 %), and occupancy 0.6499
    // and 0.6501 either side of the 0.65 threshold, which 8 bits cannot tell apart.
    let vals: [u16; 6] = [
        0,
        65535,
        205 * 257,
        50 * 257,
        (65535.0 * 0.3501) as u16,
        (65535.0 * 0.3499) as u16,
    ];
    let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        &dir.path().join("deep.png"),
        6,
        1,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    );
    let m = GridMap::load_yaml(yaml_for(dir.path(), "deep.png", "")).unwrap();
    assert_eq!(top_row(&m), "#.?#?#");
    let m = GridMap::load_yaml(yaml_for(dir.path(), "deep.png", "mode: raw\n")).unwrap();
    assert_eq!(m.get(3, 0), cell_from_probability(0.5));
    assert_eq!(m.get(0, 0), 0);
    assert_eq!(m.get(1, 0), CELL_UNKNOWN);
}

#[test]
fn scale_and_raw_modes_keep_their_values() {
    let dir = tempfile::tempdir().unwrap();
    // 0, 100, 101, 50, 128, 254.
    std::fs::write(
        dir.path().join("m.pgm"),
        b"P5\n6 1\n255\n\x00\x64\x65\x32\x80\xfe",
    )
    .unwrap();
    let m = GridMap::load_yaml(yaml_for(dir.path(), "m.pgm", "mode: scale\n")).unwrap();
    let p = |px: u8| (255 - px) as f32 / 255.0;
    assert_eq!(m.get(0, 0), CELL_MAX);
    assert_eq!(m.get(1, 0), cell_from_probability(p(100)));
    assert_eq!(m.get(4, 0), cell_from_probability(p(128)));
    assert_eq!(m.get(5, 0), 0);
    let m = GridMap::load_yaml(yaml_for(dir.path(), "m.pgm", "mode: raw\n")).unwrap();
    assert_eq!(m.get(0, 0), 0);
    assert_eq!(m.get(1, 0), CELL_MAX);
    assert_eq!(m.get(2, 0), CELL_UNKNOWN);
    assert_eq!(m.get(3, 0), cell_from_probability(0.5));
    assert_eq!(m.get(5, 0), CELL_UNKNOWN);
}

#[test]
fn yaml_errors_name_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.yaml");
    let err = |text: &str| {
        std::fs::write(&p, text).unwrap();
        GridMap::load_yaml(&p).unwrap_err()
    };
    for (text, key) in [
        (
            "image: m.pgm\nresolution: abc\norigin: [0, 0, 0]\n",
            "resolution",
        ),
        ("resolution: 0.05\norigin: [0, 0, 0]\n", "image"),
        ("image:\nresolution: 0.05\norigin: [0, 0, 0]\n", "image"),
        (
            "image: [a, b]\nresolution: 0.05\norigin: [0, 0, 0]\n",
            "image",
        ),
        ("image: m.pgm\nresolution: 0.05\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: 5\n", "origin"),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, x, 0]\n",
            "origin",
        ),
        (
            "image: m.pgm\nresolution: 0.05\norigin:\n  - 0\n  - 0\n",
            "origin",
        ),
        (
            "image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\n",
            "resolution",
        ),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 2\n",
            "negate",
        ),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: fancy\n",
            "mode",
        ),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: high\n",
            "occupied_thresh",
        ),
    ] {
        let e = err(text);
        assert!(matches!(e, MapError::Key { .. }), "{text}: {e}");
        let e = e.to_string();
        assert!(
            e.contains("broken.yaml") && e.contains(&format!("`{key}`")),
            "{text}: {e}"
        );
    }
    // Not YAML, or not a mapping: the file is named.
    for text in [
        "image: [unclosed\n",
        "- a list\n- of things\n",
        "",
        "a: 1\na: 2\n",
    ] {
        let e = err(text);
        assert!(matches!(e, MapError::Yaml { .. }), "{text:?}: {e}");
        assert!(e.to_string().contains("broken.yaml"), "{e}");
    }
}

#[test]
fn yaml_numbers_strings_and_booleans_in_the_forms_tools_write() {
    let y = Path::new("m.yaml");
    let m = MapMeta::parse(
        y,
        "image: 'a b.png'\nresolution: \"0.1\"\norigin: [1, -2.5e1, -0.0]\nnegate: true\n\
         occupied_thresh: 1\nfree_thresh: 0\nmode: raw\n",
    )
    .unwrap();
    assert_eq!(m.image, "a b.png");
    assert_eq!(m.resolution, 0.1);
    assert_eq!(m.origin, [1.0, -25.0, 0.0]);
    assert!(m.negate);
    assert_eq!((m.occupied_thresh, m.free_thresh), (1.0, 0.0));
    assert_eq!(m.mode, super::yaml::Mode::Raw);
    let m = MapMeta::parse(
        y,
        "image: 2024.pgm\nresolution: 5\norigin: [0,0,0]\nnegate: false\n",
    )
    .unwrap();
    assert_eq!(m.image, "2024.pgm");
    assert!(!m.negate);
    assert_eq!(
        (m.occupied_thresh, m.free_thresh),
        (OCCUPIED_THRESHOLD, FREE_THRESHOLD)
    );
}

#[test]
fn save_yaml_writes_the_map_server_format() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("site.yaml");
    GridMap::unknown(3, 2, 0.05, -1.5, 2.0)
        .save_yaml(&yaml)
        .unwrap();
    let text = std::fs::read_to_string(&yaml).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 6, "{text}");
    assert!(lines[0].starts_with("image: site.") && lines[0].ends_with(".pgm"));
    assert_eq!(
        &lines[1..],
        [
            "resolution: 0.050000",
            "origin: [-1.500000, 2.000000, 0.000000]",
            "negate: 0",
            "occupied_thresh: 0.65",
            "free_thresh: 0.196",
        ]
    );
    // The types map_server asks for: a string, floats, a list of 3 floats, an integer.
    let doc = &yaml_rust2::YamlLoader::load_from_str(&text).unwrap()[0];
    assert!(doc["image"].as_str().is_some());
    assert!(doc["resolution"].as_f64().is_some());
    assert_eq!(doc["origin"].as_vec().map(Vec::len), Some(3));
    assert_eq!(doc["negate"].as_i64(), Some(0));
    assert!(doc["occupied_thresh"].as_f64().is_some() && doc["free_thresh"].as_f64().is_some());
    // The image is a binary PGM.
    let image = dir.path().join(lines[0].trim_start_matches("image: "));
    assert!(std::fs::read(image).unwrap().starts_with(b"P5\n"));
}

#[test]
fn broken_or_oversized_pngs_are_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.png");
    write_png(
        &path,
        4,
        4,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &[7; 48],
    );
    let good = std::fs::read(&path).unwrap();
    for cut in [0, 8, 20, 33, 45] {
        assert!(
            super::image::decode(&path, &good[..cut]).is_err(),
            "cut at {cut}"
        );
    }
    // A header claiming 60000 x 60000 pixels: refused before any pixel buffer is made.
    let mut huge = good.clone();
    huge[16..24].copy_from_slice(&[0, 0, 0xea, 0x60, 0, 0, 0xea, 0x60]);
    let crc = crc32(&huge[12..29]);
    huge[29..33].copy_from_slice(&crc.to_be_bytes());
    let e = super::image::decode(&path, &huge).unwrap_err().to_string();
    assert!(e.contains("x.png") && e.contains("larger"), "{e}");
}

/// CRC-32 (the PNG chunk checksum), to forge a valid header in a test.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

#[test]
fn the_shipped_maps_still_load() {
    for (name, res, origin) in [
        ("maps/small-house.yaml", 0.05, (-12.5, -12.5)),
        ("maps/warehouse.yaml", 0.03, (-15.1, -25.0)),
    ] {
        let m = GridMap::load_yaml(data(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(m.resolution, res, "{name}");
        assert_eq!((m.origin_x, m.origin_y), origin, "{name}");
        assert!(
            m.cells.iter().any(|&v| GridMap::is_occupied_value(v)),
            "{name}"
        );
        assert!(m.cells.iter().any(|&v| GridMap::is_free_value(v)), "{name}");
    }
}

#[test]
fn palette_pngs_and_deep_pgms_load() {
    let dir = tempfile::tempdir().unwrap();
    // A palette of black, white and map_saver's unknown grey; index 3 is transparent black.
    let file = std::io::BufWriter::new(std::fs::File::create(dir.path().join("p.png")).unwrap());
    let mut enc = png::Encoder::new(file, 4, 1);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(vec![0, 0, 0, 255, 255, 255, 205, 205, 205, 0, 0, 0]);
    enc.set_trns(vec![255, 255, 255, 0]);
    let mut w = enc.write_header().unwrap();
    w.write_image_data(&[0, 1, 2, 3]).unwrap();
    w.finish().unwrap();
    let m = GridMap::load_yaml(yaml_for(dir.path(), "p.png", "mode: scale\n")).unwrap();
    assert_eq!(top_row(&m), "#.s?");
    // A binary PGM with maxval 1000: two big-endian bytes a sample.
    std::fs::write(
        dir.path().join("d.pgm"),
        b"P5\n3 1\n1000\n\x00\x00\x03\xe8\x03\x20",
    )
    .unwrap();
    let m = GridMap::load_yaml(yaml_for(dir.path(), "d.pgm", "")).unwrap();
    // 0, 1000 (white), 800: p 0.2, just above free_thresh 0.196.
    assert_eq!(top_row(&m), "#.?");
}
