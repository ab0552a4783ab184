//! `navtwin marker check|design`: the rigid-body marker design rules of docs/lab.md (Markers).

use super::{CliError, VerbResult, point3, print_json};
use crate::input;
use clap::Subcommand;
use nalgebra::{Point3, Vector3};
use navtwin_core::marker_design::{DesignSearch, MarkerDesignRules};
use navtwin_core::seeded::SeededRng;
use rand::SeedableRng;
use serde_json::{Value, json};
use std::path::PathBuf;

/// Arguments of `navtwin marker`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    action: Action,
    #[command(flatten)]
    rules: Rules,
}

/// The design rules, defaults from docs/lab.md (Markers and pointer; thesis Table 6.3).
#[derive(clap::Args)]
struct Rules {
    /// Spheres per marker.
    #[arg(long, global = true, default_value_t = 4)]
    spheres: usize,
    /// Shortest segment (mm).
    #[arg(long, global = true, default_value_t = 50.0)]
    d_min: f64,
    /// Longest segment (mm).
    #[arg(long, global = true, default_value_t = 100.0)]
    d_max: f64,
    /// Least difference between two segments (mm).
    #[arg(long, global = true, default_value_t = 5.0)]
    delta_d_min: f64,
    /// Least angle difference between alike segment pairs of two markers (degrees).
    #[arg(long, global = true, default_value_t = 2.0)]
    delta_alpha_min_deg: f64,
}

impl Rules {
    fn get(&self) -> MarkerDesignRules {
        MarkerDesignRules {
            spheres: self.spheres,
            d_min: self.d_min,
            d_max: self.d_max,
            delta_d_min: self.delta_d_min,
            delta_alpha_min_rad: self.delta_alpha_min_deg.to_radians(),
        }
    }
}

#[derive(Subcommand)]
enum Action {
    /// Check markers (one point file each) and, for several, every pair for distinguishability.
    /// Exits 1 when a marker breaks a rule or two markers can be confused.
    Check {
        /// Point files, one marker (its sphere centres) each.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Print one JSON object instead of a summary.
        #[arg(long)]
        json: bool,
    },
    /// Design mutually distinguishable markers by seeded random search.
    Design {
        /// Markers wanted.
        #[arg(long, default_value_t = 4)]
        count: usize,
        /// Seed of the search.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The box spheres are drawn in, "x,y,z" (mm).
        #[arg(long, default_value = "100,100,30", value_parser = parse_extent)]
        extent: Vector3<f64>,
        /// Candidate markers drawn at most.
        #[arg(long, default_value_t = 200_000)]
        max_attempts: usize,
        /// Print one JSON object instead of a summary.
        #[arg(long)]
        json: bool,
    },
}

fn parse_extent(s: &str) -> Result<Vector3<f64>, String> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|x| x.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == 3 && v.iter().all(|x| x.is_finite() && *x >= 0.0) => {
            Ok(Vector3::new(v[0], v[1], v[2]))
        }
        _ => Err(format!(
            "expected three non-negative numbers x,y,z, got {s:?}"
        )),
    }
}

fn marker_json(m: &[Point3<f64>]) -> Value {
    Value::Array(m.iter().map(point3).collect())
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let rules = a.rules.get();
    match a.action {
        Action::Check { files, json } => check(&rules, &files, json),
        Action::Design {
            count,
            seed,
            extent,
            max_attempts,
            json,
        } => {
            let search = DesignSearch {
                count,
                extent_mm: extent,
                max_attempts,
            };
            let markers = rules.design(&search, &mut SeededRng::seed_from_u64(seed))?;
            if json {
                let m: Vec<_> = markers.iter().map(|m| marker_json(m)).collect();
                print_json(&json!({ "seed": seed, "markers": m }));
                return Ok(());
            }
            println!(
                "{} distinguishable {}-sphere markers (seed {seed}), sphere centres about their centroid (mm):",
                markers.len(),
                rules.spheres
            );
            for (k, m) in markers.iter().enumerate() {
                println!("marker {k}:");
                for p in m {
                    println!("  {:9.3} {:9.3} {:9.3}", p.x, p.y, p.z);
                }
            }
            Ok(())
        }
    }
}

fn check(rules: &MarkerDesignRules, files: &[PathBuf], json: bool) -> VerbResult {
    let markers = files
        .iter()
        .map(|f| input::points(f))
        .collect::<Result<Vec<_>, _>>()?;
    let mut problems = Vec::new();
    let mut reports = Vec::new();
    for (f, m) in files.iter().zip(&markers) {
        let r = rules.check_marker(m)?;
        if !r.is_valid() {
            problems.push(format!("{}: {}", f.display(), r.violations[0]));
        }
        reports.push(r);
    }
    let mut pairs = Vec::new();
    for i in 0..markers.len() {
        for j in i + 1..markers.len() {
            let p = rules.check_pair(&markers[i], &markers[j])?;
            if !p.distinguishable() {
                problems.push(format!(
                    "{} and {} can be confused ({} alike corners)",
                    files[i].display(),
                    files[j].display(),
                    p.confusable.len()
                ));
            }
            pairs.push((i, j, p));
        }
    }
    if json {
        let m: Vec<_> = files
            .iter()
            .zip(&reports)
            .map(|(f, r)| {
                json!({
                    "file": f.display().to_string(),
                    "valid": r.is_valid(),
                    "segments": r.segments.iter().map(|s| json!({"i": s.i, "j": s.j, "length": s.length})).collect::<Vec<_>>(),
                    "min_length_difference": r.min_length_difference,
                    "violations": r.violations,
                })
            })
            .collect();
        let p: Vec<_> = pairs
            .iter()
            .map(|(i, j, p)| {
                let min = p.min_angle_difference_rad;
                json!({
                    "a": i, "b": j,
                    "distinguishable": p.distinguishable(),
                    "min_angle_difference_deg": if min.is_finite() { json!(min.to_degrees()) } else { Value::Null },
                })
            })
            .collect();
        print_json(&json!({ "markers": m, "pairs": p }));
    } else {
        for (f, r) in files.iter().zip(&reports) {
            let lengths: Vec<String> = r
                .segments
                .iter()
                .map(|s| format!("{:.2}", s.length))
                .collect();
            println!(
                "{}: {} — segments [{}] mm, closest two differ by {:.2} mm",
                f.display(),
                if r.is_valid() { "valid" } else { "INVALID" },
                lengths.join(", "),
                r.min_length_difference
            );
            for v in &r.violations {
                println!("  {v}");
            }
        }
        for (i, j, p) in &pairs {
            println!(
                "{} vs {}: {}",
                files[*i].display(),
                files[*j].display(),
                if p.distinguishable() {
                    "distinguishable"
                } else {
                    "CONFUSABLE"
                }
            );
        }
    }
    match problems.first() {
        None => Ok(()),
        Some(first) if problems.len() == 1 => Err(CliError::Check(first.clone())),
        Some(first) => Err(CliError::Check(format!(
            "{first} (and {} more)",
            problems.len() - 1
        ))),
    }
}
