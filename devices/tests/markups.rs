//! Slicer markups files: a Slicer-written `.fcsv` (devices/tests/data/slicer/PROVENANCE.md)
//! read to the right points, `.mrk.json` in Slicer's field set with LPS/RAS honoured, the
//! writer read back exactly, and every bad file refused with the field named.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::Point3;
use navtwin_devices::markups::{Markups, MarkupsError};
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/slicer")
        .join(name)
}

#[test]
fn the_slicer_written_fcsv_reads_to_its_26_landmarks_in_ras() {
    let m = Markups::read(&data("TrXFiducials.fcsv")).unwrap();
    assert_eq!(m.points.len(), 26);
    // `# CoordinateSystem = 0`: RAS, taken as written.
    assert_eq!(m.points[0].label, "T3L");
    assert_eq!(
        m.points[0].position,
        Point3::new(-38.4044, -27.1338, -39.4813)
    );
    assert_eq!(m.points[9].label, "T7R");
    assert_eq!(
        m.points[9].position,
        Point3::new(35.4157, -27.2084, -121.858)
    );
    assert_eq!(m.points[25].label, "L3R");
    assert_eq!(m.points[25].position, Point3::new(20.452, 17.143, -319.977));
}

/// A point list with the fields a Slicer 5 `.mrk.json` holds (two nodes, LPS and RAS).
const SLICER_FIELDS: &str = r#"{
    "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
    "markups": [
        {
            "type": "Fiducial",
            "coordinateSystem": "LPS",
            "coordinateUnits": "mm",
            "locked": false,
            "fixedNumberOfControlPoints": false,
            "labelFormat": "%N-%d",
            "lastUsedControlPointNumber": 2,
            "controlPoints": [
                {
                    "id": "1", "label": "F-1", "description": "", "associatedNodeID": "",
                    "position": [-119.99975000000006, -69.79566836734692, 0.700000000000017],
                    "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0],
                    "selected": true, "locked": false, "visibility": true,
                    "positionStatus": "defined"
                },
                {
                    "id": "2", "label": "F-2", "description": "", "associatedNodeID": "",
                    "position": [90.5, -62.25, 3.0],
                    "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0],
                    "selected": true, "locked": false, "visibility": true,
                    "positionStatus": "preview"
                }
            ],
            "measurements": [],
            "display": {"visibility": true, "glyphType": "Sphere3D", "glyphScale": 3.0}
        },
        {
            "type": "Fiducial",
            "name": "second",
            "coordinateSystem": "RAS",
            "controlPoints": [{"label": "G-1", "position": [1.5, 2.5, 3.5]}]
        }
    ]
}"#;

#[test]
fn mrk_json_lps_points_are_ras_with_x_and_y_negated() {
    let m = Markups::parse_mrk_json(SLICER_FIELDS).unwrap();
    assert_eq!(m.points.len(), 3);
    assert_eq!(m.points[0].label, "F-1");
    assert_eq!(
        m.points[0].position,
        Point3::new(119.99975000000006, 69.79566836734692, 0.700000000000017)
    );
    assert_eq!(m.points[1].position, Point3::new(-90.5, 62.25, 3.0));
    assert_eq!(m.points[2].position, Point3::new(1.5, 2.5, 3.5));
}

#[test]
fn what_is_written_reads_back_to_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    let m = Markups::read(&data("TrXFiducials.fcsv")).unwrap();
    let mut m = Markups {
        name: "phantom".into(),
        ..m
    };
    m.points[0].position.x = 0.1 + 0.2; // not a short decimal
    let path = dir.path().join("p.mrk.json");
    m.write_mrk_json(&path).unwrap();
    let back = Markups::read(&path).unwrap();
    assert_eq!(back, m);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"coordinateSystem\": \"LPS\""));
    assert!(text.contains("markups-schema-v1.0.3.json#"));
    // The writer refuses NaN rather than writing `null`.
    m.points[3].position.y = f64::NAN;
    assert_eq!(
        m.write_mrk_json(&path),
        Err(MarkupsError::Invalid {
            field: "markups[0].controlPoints[3].position".into(),
            expected: "finite numbers"
        })
    );
}

fn json_error(points: &str) -> MarkupsError {
    Markups::parse_mrk_json(&format!(r#"{{"markups":[{{"controlPoints":{points}}}]}}"#))
        .unwrap_err()
}

fn field_of(e: &MarkupsError) -> &str {
    match e {
        MarkupsError::Missing { field }
        | MarkupsError::Invalid { field, .. }
        | MarkupsError::Undefined { field } => field,
        e => panic!("no field in {e:?}"),
    }
}

#[test]
fn bad_mrk_json_is_refused_naming_the_field() {
    let cases = [
        (
            r#"[{"position":[1,2,3]},{}]"#,
            "markups[0].controlPoints[1].position",
        ),
        (
            r#"[{"position":[1,2]}]"#,
            "markups[0].controlPoints[0].position",
        ),
        (
            r#"[{"position":[1,"x",3]}]"#,
            "markups[0].controlPoints[0].position[1]",
        ),
        (
            r#"[{"position":[1,2,null]}]"#,
            "markups[0].controlPoints[0].position[2]",
        ),
        (
            r#"[{"position":[1,2,3],"positionStatus":"undefined"}]"#,
            "markups[0].controlPoints[0]",
        ),
        (
            r#"[{"position":[1,2,3],"positionStatus":"maybe"}]"#,
            "markups[0].controlPoints[0].positionStatus",
        ),
        (
            r#"[{"position":[1,2,3],"label":7}]"#,
            "markups[0].controlPoints[0].label",
        ),
        (r#"{"a":1}"#, "markups[0].controlPoints"),
        (r#"[5]"#, "markups[0].controlPoints[0]"),
    ];
    for (points, field) in cases {
        assert_eq!(field_of(&json_error(points)), field, "{points}");
    }
    let e =
        Markups::parse_mrk_json(r#"{"markups":[{"coordinateSystem":"IJK","controlPoints":[]}]}"#)
            .unwrap_err();
    assert_eq!(field_of(&e), "markups[0].coordinateSystem");
    let e = Markups::parse_mrk_json(r#"{"markups":[{"coordinateUnits":"in","controlPoints":[]}]}"#)
        .unwrap_err();
    assert_eq!(field_of(&e), "markups[0].coordinateUnits");
    assert_eq!(
        field_of(&Markups::parse_mrk_json("{}").unwrap_err()),
        "markups"
    );
    assert_eq!(
        Markups::parse_mrk_json(r#"{"markups":[{"controlPoints":[]}]}"#),
        Err(MarkupsError::Empty)
    );
    assert_eq!(
        Markups::parse_mrk_json("{\n \"markups\": ["),
        Err(MarkupsError::NotJson {
            line: 2,
            column: 13
        })
    );
}

#[test]
fn bad_fcsv_is_refused_naming_the_line_and_column() {
    let header = "# Markups fiducial file version = 4.5\n# CoordinateSystem = 0\n\
                  # columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n";
    let e = Markups::parse_fcsv(&format!("{header}a,1,2,nan,0,0,0,1,1,1,0,F-1,,\n")).unwrap_err();
    assert_eq!(field_of(&e), "line 4: z");
    let e =
        Markups::parse_fcsv(&format!("{header}a,1,2,3,0,0,0,1,1,1,0,F-1,,\nb,1\n")).unwrap_err();
    assert_eq!(field_of(&e), "line 5: y");
    let e = Markups::parse_fcsv("# CoordinateSystem = 7\n").unwrap_err();
    assert_eq!(field_of(&e), "line 1: CoordinateSystem");
    assert_eq!(Markups::parse_fcsv(header), Err(MarkupsError::Empty));
    // LPS (Slicer 5 writes the word), a label with a comma in quotes.
    let m = Markups::parse_fcsv(
        "# CoordinateSystem = LPS\n# columns = id,x,y,z,label\n1,1,2,3,\"a, b\"\n",
    )
    .unwrap();
    assert_eq!(m.points[0].position, Point3::new(-1.0, -2.0, 3.0));
    assert_eq!(m.points[0].label, "a, b");
}

#[test]
fn files_are_named_in_the_error_and_other_kinds_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mrk.json");
    std::fs::write(&p, r#"{"markups":[{"controlPoints":[{}]}]}"#).unwrap();
    let e = Markups::read(&p).unwrap_err();
    assert!(
        matches!(&e, MarkupsError::InFile { path, .. } if path == &p),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .contains("markups[0].controlPoints[0].position is missing")
    );
    let csv = dir.path().join("points.csv");
    std::fs::write(&csv, "1,2,3\n").unwrap();
    assert!(matches!(
        Markups::read(&csv),
        Err(MarkupsError::UnknownKind { .. })
    ));
}
