//! 3D Slicer's markups files: a phantom's fiducials in ([`read_phantom`], navtwin-model's
//! `Phantom`), measured and registered points out.
//!
//! **`.mrk.json`** (Slicer ≥ 4.11; the schema is Slicer's
//! `Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json`): an object with
//! `"@schema"` and `"markups"`, an array of markups nodes, each with an optional
//! `"coordinateSystem"` (`"LPS"`, Slicer's default for files and the default here when absent,
//! or `"RAS"`), an optional `"coordinateUnits"` (`"mm"` or `"um"`) and `"controlPoints"`,
//! each with `"position"` (three numbers), an optional `"label"` and an optional
//! `"positionStatus"` (`"defined"`, `"preview"`, `"undefined"`). Every node's control points
//! are read, in file order; an `"undefined"` point (placed in no view) is refused, since a
//! phantom with a fiducial missing would shift the pairing of the others.
//!
//! **`.fcsv`** (Slicer 4's fiducial list, "Markups fiducial file version = 4.x"): `#` header
//! lines — `# CoordinateSystem = 0` (RAS) / `1` (LPS), or the words `RAS` / `LPS` as Slicer 5
//! writes them, and `# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID`
//! naming the columns (that order when absent) — then one comma-separated row per point,
//! a field in double quotes when it holds a comma.
//!
//! **Frames.** navtwin's frames are physical, in mm; a markups point is read into Slicer's
//! **RAS** world coordinates, the frame in which Slicer applies the transforms navtwin sends
//! it over OpenIGTLink: a point written `(x, y, z)` in an LPS file is `(−x, −y, z)` in RAS, one
//! in a RAS file is taken as written, micrometres are divided by 1000. A phantom's model frame
//! M is therefore its markups' RAS frame, and a model point written back by
//! [`Markups::to_mrk_json`] (LPS, as Slicer writes) lands where Slicer shows the original.
//!
//! Every reader checks the whole file and refuses it with a [`MarkupsError`] naming the
//! field (`markups[0].controlPoints[3].position`, `line 7: x`): no half-loaded phantom, no
//! NaN.

use crate::calibration_files::{MAX_FILE_BYTES, write_text};
use nalgebra::Point3;
use navtwin_model::phantom::{Phantom, PhantomError};
use serde_json::{Value, json};
use std::io::Read;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The schema written into `.mrk.json` files (Slicer's current markups schema).
pub const MRK_JSON_SCHEMA: &str = "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#";

/// Why a markups file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MarkupsError {
    /// The file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The file is larger than [`MAX_FILE_BYTES`].
    #[error("{path}: larger than {MAX_FILE_BYTES} bytes, not a markups file")]
    TooLarge {
        /// The file.
        path: PathBuf,
    },
    /// Neither `.mrk.json` / `.json` nor `.fcsv`.
    #[error("{path}: not a markups file (.mrk.json or .fcsv)")]
    UnknownKind {
        /// The file.
        path: PathBuf,
    },
    /// A `.mrk.json` that is not JSON.
    #[error("not JSON (line {line}, column {column})")]
    NotJson {
        /// 1-based line of the syntax error.
        line: usize,
        /// 1-based column.
        column: usize,
    },
    /// A required field is absent.
    #[error("{field} is missing")]
    Missing {
        /// The field, as a path (`markups[0].controlPoints`, `line 4: z`).
        field: String,
    },
    /// A field holds something its format does not allow.
    #[error("{field}: expected {expected}")]
    Invalid {
        /// The field, as a path.
        field: String,
        /// What the format allows there.
        expected: &'static str,
    },
    /// A control point that was never placed (`positionStatus` `"undefined"`).
    #[error("{field} is undefined (a point never placed)")]
    Undefined {
        /// The control point.
        field: String,
    },
    /// The file holds no control point.
    #[error("no control points")]
    Empty,
    /// The points do not make a phantom ([`navtwin_model::phantom::Phantom::from_points`]).
    #[error(transparent)]
    Phantom(#[from] PhantomError),
    /// The same error, naming the file.
    #[error("{path}: {error}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// The error in it.
        error: Box<MarkupsError>,
    },
}

/// Result of this module.
pub type Result<T> = std::result::Result<T, MarkupsError>;

/// One control point: its label and its position in RAS (mm).
#[derive(Debug, Clone, PartialEq)]
pub struct ControlPoint {
    /// The point's label (`F-1`, `T3L`); empty when the file has none.
    pub label: String,
    /// The position in Slicer's RAS frame (mm).
    pub position: Point3<f64>,
}

/// A point list: what a markups file holds, in RAS (mm).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Markups {
    /// The node's name (written as `"name"`; the first node's when read, else empty).
    pub name: String,
    /// The control points in file order.
    pub points: Vec<ControlPoint>,
}

fn invalid(field: impl Into<String>, expected: &'static str) -> MarkupsError {
    MarkupsError::Invalid {
        field: field.into(),
        expected,
    }
}

fn missing(field: impl Into<String>) -> MarkupsError {
    MarkupsError::Missing {
        field: field.into(),
    }
}

/// An LPS point as RAS (and back: the flip is its own inverse).
fn flip_lps_ras(p: [f64; 3]) -> [f64; 3] {
    [-p[0], -p[1], p[2]]
}

/// A finite number, else the error naming `field`.
fn finite(v: Option<f64>, field: &str) -> Result<f64> {
    v.filter(|x| x.is_finite())
        .ok_or_else(|| invalid(field, "a finite number"))
}

/// The frame a node's positions are written in.
#[derive(Clone, Copy)]
enum System {
    Lps,
    Ras,
}

impl System {
    fn to_ras(self, p: [f64; 3]) -> [f64; 3] {
        match self {
            System::Lps => flip_lps_ras(p),
            System::Ras => p,
        }
    }
}

impl Markups {
    /// The positions (RAS, mm), in order.
    pub fn positions(&self) -> Vec<Point3<f64>> {
        self.points.iter().map(|p| p.position).collect()
    }

    /// A point list named `name` of `positions` (RAS, mm) labelled `{name}-1`, `{name}-2`, …
    /// (Slicer's default label format `%N-%d`).
    pub fn from_positions(name: &str, positions: &[Point3<f64>]) -> Self {
        Self {
            name: name.to_owned(),
            points: positions
                .iter()
                .enumerate()
                .map(|(i, p)| ControlPoint {
                    label: format!("{name}-{}", i + 1),
                    position: *p,
                })
                .collect(),
        }
    }

    /// Parses a `.mrk.json` document (module docs for the fields read).
    pub fn parse_mrk_json(text: &str) -> Result<Self> {
        let doc: Value = serde_json::from_str(text).map_err(|e| MarkupsError::NotJson {
            line: e.line(),
            column: e.column(),
        })?;
        let nodes = doc
            .get("markups")
            .ok_or_else(|| missing("markups"))?
            .as_array()
            .ok_or_else(|| invalid("markups", "an array of markups nodes"))?;
        let mut out = Markups::default();
        for (n, node) in nodes.iter().enumerate() {
            let at = format!("markups[{n}]");
            if !node.is_object() {
                return Err(invalid(at, "an object"));
            }
            if n == 0
                && let Some(name) = node.get("name")
            {
                out.name = name
                    .as_str()
                    .ok_or_else(|| invalid(format!("{at}.name"), "a string"))?
                    .to_owned();
            }
            let system = match node.get("coordinateSystem") {
                None => System::Lps,
                Some(v) => match v.as_str() {
                    Some("LPS") => System::Lps,
                    Some("RAS") => System::Ras,
                    _ => {
                        return Err(invalid(
                            format!("{at}.coordinateSystem"),
                            "\"LPS\" or \"RAS\"",
                        ));
                    }
                },
            };
            let scale = match node.get("coordinateUnits") {
                None => 1.0,
                Some(v) => match v.as_str() {
                    Some("mm") => 1.0,
                    Some("um") => 1e-3,
                    _ => return Err(invalid(format!("{at}.coordinateUnits"), "\"mm\" or \"um\"")),
                },
            };
            let points = node
                .get("controlPoints")
                .ok_or_else(|| missing(format!("{at}.controlPoints")))?
                .as_array()
                .ok_or_else(|| invalid(format!("{at}.controlPoints"), "an array"))?;
            for (i, point) in points.iter().enumerate() {
                out.points.push(control_point(
                    point,
                    &format!("{at}.controlPoints[{i}]"),
                    system,
                    scale,
                )?);
            }
        }
        if out.points.is_empty() {
            return Err(MarkupsError::Empty);
        }
        Ok(out)
    }

    /// Parses a legacy `.fcsv` fiducial list (module docs for the header and columns).
    pub fn parse_fcsv(text: &str) -> Result<Self> {
        const DEFAULT_COLUMNS: &str =
            "id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID";
        let mut system = System::Ras;
        let mut columns: Vec<String> = split_fields(DEFAULT_COLUMNS);
        let mut out = Markups::default();
        for (n, line) in text.lines().enumerate() {
            let at = n + 1;
            let line = line.trim_end_matches('\r');
            if let Some(header) = line.strip_prefix('#') {
                let Some((key, value)) = header.split_once('=') else {
                    continue;
                };
                match key.trim() {
                    "CoordinateSystem" => {
                        system = match value.trim() {
                            "0" | "RAS" => System::Ras,
                            "1" | "LPS" => System::Lps,
                            _ => {
                                return Err(invalid(
                                    format!("line {at}: CoordinateSystem"),
                                    "0 or RAS, 1 or LPS",
                                ));
                            }
                        }
                    }
                    "columns" => columns = split_fields(value.trim()),
                    _ => {}
                }
                continue;
            }
            if line.trim().is_empty() {
                continue;
            }
            let fields = split_fields(line);
            let field = |name: &str| -> Option<&str> {
                let i = columns.iter().position(|c| c == name)?;
                fields.get(i).map(|s| s.as_str())
            };
            let mut p = [0.0; 3];
            for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                let name = format!("line {at}: {axis}");
                let text = field(axis).ok_or_else(|| missing(name.clone()))?;
                p[k] = finite(text.trim().parse::<f64>().ok(), &name)?;
            }
            let p = system.to_ras(p);
            out.points.push(ControlPoint {
                label: field("label").unwrap_or_default().to_owned(),
                position: Point3::new(p[0], p[1], p[2]),
            });
        }
        if out.points.is_empty() {
            return Err(MarkupsError::Empty);
        }
        Ok(out)
    }

    /// The point list as a `.mrk.json` document as Slicer writes one: schema v1.0.3, one
    /// `Fiducial` node, `coordinateSystem` `"LPS"`, `coordinateUnits` `"mm"`, every point
    /// `"defined"`. Numbers are written in the shortest form that reads back to the same
    /// `f64`.
    pub fn to_mrk_json(&self) -> String {
        let points: Vec<Value> = self
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let lps = flip_lps_ras([p.position.x, p.position.y, p.position.z]);
                json!({
                    "id": (i + 1).to_string(),
                    "label": p.label,
                    "position": lps,
                    "positionStatus": "defined",
                })
            })
            .collect();
        let doc = json!({
            "@schema": MRK_JSON_SCHEMA,
            "markups": [{
                "type": "Fiducial",
                "name": self.name,
                "coordinateSystem": "LPS",
                "coordinateUnits": "mm",
                "controlPoints": points,
            }],
        });
        // A `Value` of strings and finite numbers always serialises; NaN would be `null`.
        let mut text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Reads a markups file by its name: `.mrk.json` or `.json`, else `.fcsv`.
    pub fn read(path: &Path) -> Result<Self> {
        let kind = kind_of(path)?;
        let in_file = |e| MarkupsError::InFile {
            path: path.to_path_buf(),
            error: Box::new(e),
        };
        let io = |e: std::io::Error| MarkupsError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let mut text = String::new();
        std::fs::File::open(path)
            .map_err(io)?
            .take(MAX_FILE_BYTES + 1)
            .read_to_string(&mut text)
            .map_err(io)?;
        if text.len() as u64 > MAX_FILE_BYTES {
            return Err(MarkupsError::TooLarge {
                path: path.to_path_buf(),
            });
        }
        match kind {
            Kind::Json => Self::parse_mrk_json(&text),
            Kind::Fcsv => Self::parse_fcsv(&text),
        }
        .map_err(in_file)
    }

    /// The phantom whose fiducials are these points, in order (RAS, mm: its model frame M).
    pub fn phantom(&self) -> Result<Phantom> {
        Ok(Phantom::from_points(self.positions())?)
    }

    /// Writes the point list as `.mrk.json` ([`Markups::to_mrk_json`]) through a temporary
    /// file and a rename. Refuses a non-finite position (JSON has no NaN).
    pub fn write_mrk_json(&self, path: &Path) -> Result<()> {
        if let Some(i) = self
            .points
            .iter()
            .position(|p| !p.position.iter().all(|v| v.is_finite()))
        {
            return Err(invalid(
                format!("markups[0].controlPoints[{i}].position"),
                "finite numbers",
            ));
        }
        write_text(path, &self.to_mrk_json()).map_err(|e| MarkupsError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

/// The phantom a markups file (`.mrk.json` or `.fcsv`) defines: its points, in file order,
/// as the fiducials in the phantom's model frame M (the file's RAS).
pub fn read_phantom(path: &Path) -> Result<Phantom> {
    Markups::read(path)?
        .phantom()
        .map_err(|e| MarkupsError::InFile {
            path: path.to_path_buf(),
            error: Box::new(e),
        })
}

/// The two file kinds.
enum Kind {
    Json,
    Fcsv,
}

fn kind_of(path: &Path) -> Result<Kind> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    if name.ends_with(".json") {
        Ok(Kind::Json)
    } else if name.ends_with(".fcsv") {
        Ok(Kind::Fcsv)
    } else {
        Err(MarkupsError::UnknownKind {
            path: path.to_path_buf(),
        })
    }
}

/// One `.mrk.json` control point at `at`, in RAS mm.
fn control_point(point: &Value, at: &str, system: System, scale: f64) -> Result<ControlPoint> {
    if !point.is_object() {
        return Err(invalid(at, "an object"));
    }
    match point.get("positionStatus") {
        None => {}
        Some(v) => match v.as_str() {
            Some("defined" | "preview") => {}
            Some("undefined") => {
                return Err(MarkupsError::Undefined {
                    field: at.to_owned(),
                });
            }
            _ => {
                return Err(invalid(
                    format!("{at}.positionStatus"),
                    "\"defined\", \"preview\" or \"undefined\"",
                ));
            }
        },
    }
    let field = format!("{at}.position");
    let xyz = point
        .get("position")
        .ok_or_else(|| missing(field.clone()))?
        .as_array()
        .filter(|a| a.len() == 3)
        .ok_or_else(|| invalid(field.clone(), "an array of three numbers"))?;
    let mut p = [0.0; 3];
    for (k, v) in xyz.iter().enumerate() {
        p[k] = finite(v.as_f64(), &format!("{field}[{k}]"))? * scale;
    }
    let p = system.to_ras(p);
    let label = match point.get("label") {
        None => String::new(),
        Some(v) => v
            .as_str()
            .ok_or_else(|| invalid(format!("{at}.label"), "a string"))?
            .to_owned(),
    };
    Ok(ControlPoint {
        label,
        position: Point3::new(p[0], p[1], p[2]),
    })
}

/// Splits one comma-separated line, a field in double quotes keeping its commas (`""` is a
/// quote inside one).
fn split_fields(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                if let Some(f) = fields.last_mut() {
                    f.push('"');
                }
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(String::new()),
            (c, _) => {
                if let Some(f) = fields.last_mut() {
                    f.push(c);
                }
            }
        }
    }
    fields
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_fields_keep_their_commas() {
        assert_eq!(
            split_fields(r#"a,"b, c","say ""hi""",d"#),
            vec!["a", "b, c", r#"say "hi""#, "d"]
        );
    }

    #[test]
    fn lps_is_ras_with_x_and_y_negated() {
        let ras = Markups::parse_mrk_json(
            r#"{"markups":[{"coordinateSystem":"RAS","controlPoints":[{"position":[1,2,3]}]}]}"#,
        )
        .unwrap();
        let lps =
            Markups::parse_mrk_json(r#"{"markups":[{"controlPoints":[{"position":[-1,-2,3]}]}]}"#)
                .unwrap();
        assert_eq!(ras.points, lps.points);
        let um = Markups::parse_mrk_json(
            r#"{"markups":[{"coordinateSystem":"RAS","coordinateUnits":"um","controlPoints":[{"position":[1000,2000,3000]}]}]}"#,
        )
        .unwrap();
        assert_eq!(um.points, ras.points);
    }

    #[test]
    fn a_markups_file_is_a_phantom_of_its_points_in_ras() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("p.mrk.json");
        std::fs::write(
            &path,
            r#"{"markups":[{"controlPoints":[{"position":[-1,-2,3]},{"position":[4,5,6]}]}]}"#,
        )
        .unwrap();
        let phantom = read_phantom(&path).unwrap();
        assert_eq!(
            phantom.fiducials(),
            &[Point3::new(1.0, 2.0, 3.0), Point3::new(-4.0, -5.0, 6.0)]
        );
        // An empty list of points is the markups' refusal, naming the file.
        let empty = Markups::default().phantom();
        assert_eq!(empty, Err(MarkupsError::Phantom(PhantomError::Empty)));
        std::fs::write(&path, r#"{"markups":[{"controlPoints":[]}]}"#).unwrap();
        let err = read_phantom(&path).unwrap_err().to_string();
        assert!(
            err.contains("p.mrk.json") && err.contains("no control points"),
            "{err}"
        );
    }
}
