//! `navtwin slicer-scene --out DIR [--config CFG]`: writes the Slicer side of navigation
//! (thesis §8) — the mock-up and end-effector models (STL) and a scene (`navtwin.mrml`)
//! wiring them to the transforms `navtwin live CFG` streams and receives (docs/slicer.md).

use super::{CliError, VerbResult};
use navtwin_nav::LiveError;
use navtwin_nav::slicer_scene::{SlicerSceneError, write_scene};
use std::path::PathBuf;

/// Arguments of `navtwin slicer-scene`.
#[derive(clap::Args)]
pub struct Args {
    /// Directory to write `navtwin.mrml`, `mockup.stl` and `end_effector.stl` into
    /// (created if needed; the three files are replaced).
    #[arg(long)]
    out: PathBuf,
    /// The live configuration the scene is for: its tool length, STATUS name and Slicer
    /// link.
    #[arg(long, default_value = "config/live-sim.toml")]
    config: PathBuf,
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let cfg = super::live_config(&a.config)?;
    let files = write_scene(&a.out, &cfg).map_err(|e| match e {
        SlicerSceneError::Write { path, source } => CliError::Write {
            path: path.display().to_string(),
            source,
        },
        SlicerSceneError::Invalid(message) => CliError::Live(LiveError::Config {
            path: a.config.clone(),
            message,
        }),
        SlicerSceneError::Phantom(e) => CliError::Live(*e),
        SlicerSceneError::Markups(e) => CliError::Markups(e),
    })?;
    let n = &files.names;
    println!(
        "scene {}: mock-up on {}, opaque end-effector on {}, half-transparent on {} (sent), STATUS {:?}",
        files.scene.display(),
        n.reference,
        n.current,
        n.target,
        n.status
    );
    println!(
        "mock-up {} ({} triangles), end-effector {} ({} triangles)",
        files.mockup.display(),
        files.mockup_triangles,
        files.end_effector.display(),
        files.end_effector_triangles
    );
    match &files.connector {
        Some(c) => println!(
            "connector: client of {}:{} — load the scene, then tick Active in OpenIGTLinkIF",
            c.host, c.port
        ),
        None => println!(
            "no [slicer] link in {}: no connector written",
            a.config.display()
        ),
    }
    Ok(())
}
