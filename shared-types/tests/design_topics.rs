//! `docs/DESIGN.md`'s table of each service's inputs and outputs, checked against the code: the
//! topic constants of `shared_types::topics` and the `subscriber(&topics::X)` /
//! `publisher(&topics::X)` calls in each service's non-test source. A service that starts reading
//! or writing a topic without the table saying so (or the reverse) fails this test, so the table a
//! newcomer reads is the wiring that runs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `IDENT -> "name"` for every `pub const IDENT: Topic<..> = Topic::new("name", ..)`.
fn topic_constants() -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(root().join("shared-types/src/topics.rs")).unwrap();
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let Some(rest) = line.trim().strip_prefix("pub const ") else {
            continue;
        };
        let Some((ident, tail)) = rest.split_once(':') else {
            continue;
        };
        if let Some(after) = tail.split_once("Topic::new(\"") {
            let name = after.1.split('"').next().unwrap();
            out.insert(ident.trim().to_string(), name.to_string());
        }
    }
    out
}

/// The backticked words of a table cell.
fn backticked(cell: &str) -> BTreeSet<String> {
    cell.split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, s)| s.to_string())
        .collect()
}

/// service -> (consumes, produces), from the table whose header starts `| service | consumes |`.
fn design_table() -> BTreeMap<String, (BTreeSet<String>, BTreeSet<String>)> {
    let text = std::fs::read_to_string(root().join("docs/DESIGN.md")).unwrap();
    let mut rows = BTreeMap::new();
    let mut in_table = false;
    for line in text.lines() {
        if line.starts_with("| service | consumes | produces |") {
            in_table = true;
            continue;
        }
        if in_table {
            if !line.starts_with('|') {
                break;
            }
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            if cells.len() < 4 || cells[1].starts_with("---") {
                continue;
            }
            let service = cells[1].split_whitespace().next().unwrap().to_string();
            rows.insert(service, (backticked(cells[2]), backticked(cells[3])));
        }
    }
    rows
}

/// The non-test `.rs` files below `dir`: `tests.rs`, `tests/` folders and everything after a
/// `#[cfg(test)]` line are left out.
fn source_files(dir: &Path, out: &mut Vec<String>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if path.is_dir() {
            if name != "tests" {
                source_files(&path, out);
            }
        } else if name.ends_with(".rs") && name != "tests.rs" {
            let text = std::fs::read_to_string(&path).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap().to_string();
            out.push(code);
        }
    }
}

/// Topic constants named in `kind(&topics::X` calls (`kind` = `subscriber` or `publisher`).
fn calls(code: &str, kind: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let pattern = format!("{kind}(");
    for (i, _) in code.match_indices(&pattern) {
        let after = code[i + pattern.len()..].trim_start();
        let after = after.trim_start_matches('&').trim_start();
        if let Some(rest) = after.strip_prefix("topics::") {
            let ident: String = rest
                .chars()
                .take_while(|c| c.is_ascii_uppercase() || *c == '_')
                .collect();
            if !ident.is_empty() {
                found.insert(ident);
            }
        }
    }
    found
}

#[test]
fn every_topic_constant_is_in_the_design_table() {
    let constants = topic_constants();
    assert!(
        constants.len() >= 10,
        "parsed only {constants:?} from topics.rs"
    );
    let table = design_table();
    let named: BTreeSet<String> = table
        .values()
        .flat_map(|(c, p)| c.iter().chain(p))
        .cloned()
        .collect();
    for (ident, name) in &constants {
        assert!(
            named.contains(name),
            "topics::{ident} (`{name}`) is in no row of docs/DESIGN.md's service table"
        );
    }
    let known: BTreeSet<&String> = constants.values().collect();
    for name in &named {
        assert!(
            known.contains(name),
            "docs/DESIGN.md's service table names `{name}`, which is no topic in topics.rs"
        );
    }
}

#[test]
fn each_service_reads_and_writes_what_the_design_table_says() {
    let constants = topic_constants();
    let table = design_table();
    for service in [
        "sensor",
        "mapper",
        "localizer",
        "planner",
        "controller",
        "actuator",
        "console",
        "world",
    ] {
        let (consumes, produces) = table
            .get(service)
            .unwrap_or_else(|| panic!("docs/DESIGN.md's service table has no row `{service}`"));
        let mut code = Vec::new();
        source_files(
            &root().join("services").join(service).join("src"),
            &mut code,
        );
        assert!(!code.is_empty(), "no source for {service}");
        let names = |kind: &str| -> BTreeSet<String> {
            code.iter()
                .flat_map(|c| calls(c, kind))
                .map(|ident| {
                    constants
                        .get(&ident)
                        .unwrap_or_else(|| panic!("{service}: topics::{ident} is no topic"))
                        .clone()
                })
                .collect()
        };
        assert_eq!(
            &names("subscriber"),
            consumes,
            "{service}: the topics its code subscribes (left) and docs/DESIGN.md's consumes column (right)"
        );
        assert_eq!(
            &names("publisher"),
            produces,
            "{service}: the topics its code publishes (left) and docs/DESIGN.md's produces column (right)"
        );
    }
}

#[test]
fn the_call_scanner_reads_both_spellings() {
    let code = "let a = rt.subscriber(&topics::SCAN)?;\nlet b = rt.publisher(\n    &topics::WHEEL_COMMAND,\n)?;\nrt.subscriber(&topics::health(s));";
    assert_eq!(
        calls(code, "subscriber"),
        BTreeSet::from(["SCAN".to_string()])
    );
    assert_eq!(
        calls(code, "publisher"),
        BTreeSet::from(["WHEEL_COMMAND".to_string()])
    );
}
