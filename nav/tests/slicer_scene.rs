//! The Slicer scene of `navtwin slicer-scene` (navtwin_nav::slicer_scene), read back with
//! independent parsers: the STLs with stl_io, the scene with quick-xml. Tolerances: STL
//! coordinates are f32, so positions of the ~100 mm models are checked to 1e-4 mm.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Matrix4, Point3, Vector3};
use navtwin_core::mockup::fiducials;
use navtwin_devices::openigtlink::names;
use navtwin_lab::device_set::SlicerConfig;
use navtwin_model::mockup::MARK_DEPTH_MM;
use navtwin_nav::LiveConfig;
use navtwin_nav::slicer_scene::{
    END_EFFECTOR_STL, EndEffectorModel, INITIAL_TARGET_STANDOFF_MM, MARK_RADIUS_MM, MOCKUP_STL,
    SCENE_MRML, write_scene,
};
use quick_xml::events::Event;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Position tolerance for f32 STL coordinates (mm).
const TOL_MM: f64 = 1e-4;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

fn live_sim() -> LiveConfig {
    LiveConfig::load(&workspace().join("config/live-sim.toml")).unwrap()
}

fn read_stl(path: &Path) -> stl_io::IndexedMesh {
    let mut f = std::fs::File::open(path).unwrap();
    stl_io::read_stl(&mut f).unwrap()
}

fn points(mesh: &stl_io::IndexedMesh) -> Vec<Point3<f64>> {
    mesh.vertices
        .iter()
        .map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64))
        .collect()
}

/// Closed and manifold with consistent winding: every directed edge once, and its reverse
/// once (so every edge has exactly two triangles); no zero-area face (stl_io's check).
fn assert_closed_manifold(mesh: &stl_io::IndexedMesh) {
    mesh.validate().unwrap();
    let mut directed = HashSet::new();
    for f in &mesh.faces {
        let v = f.vertices;
        for k in 0..3 {
            assert!(
                directed.insert((v[k], v[(k + 1) % 3])),
                "edge {:?} used twice in one direction",
                (v[k], v[(k + 1) % 3])
            );
        }
    }
    for &(a, b) in &directed {
        assert!(directed.contains(&(b, a)), "edge ({a}, {b}) has one side");
    }
}

fn signed_volume(mesh: &stl_io::IndexedMesh) -> f64 {
    let p = points(mesh);
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.vertices.map(|i| p[i].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

fn bounds(p: &[Point3<f64>]) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Point3::from([f64::INFINITY; 3]);
    let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
    for q in p {
        lo = lo.inf(q);
        hi = hi.sup(q);
    }
    (lo, hi)
}

/// One element of the scene: tag and attributes.
#[derive(Debug, Clone)]
struct Node {
    tag: String,
    attrs: HashMap<String, String>,
}

impl Node {
    fn get(&self, k: &str) -> &str {
        self.attrs
            .get(k)
            .map(String::as_str)
            .unwrap_or_else(|| panic!("{} has no {k}", self.tag))
    }

    /// Node references by role (`references="role:id id;role:id;"`).
    fn references(&self) -> HashMap<String, Vec<String>> {
        let mut out = HashMap::new();
        for part in self
            .attrs
            .get("references")
            .map(String::as_str)
            .unwrap_or("")
            .split(';')
            .filter(|s| !s.is_empty())
        {
            let (role, ids) = part.split_once(':').unwrap();
            out.insert(
                role.to_owned(),
                ids.split_whitespace().map(str::to_owned).collect(),
            );
        }
        out
    }

    fn reference(&self, role: &str) -> String {
        let refs = self.references();
        let ids = refs
            .get(role)
            .unwrap_or_else(|| panic!("{} has no {role}", self.tag));
        assert_eq!(ids.len(), 1);
        ids[0].clone()
    }
}

/// The scene's nodes (the MRML root's children), checking the document is well formed.
fn parse_scene(text: &str) -> Vec<Node> {
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0;
    let mut root = None;
    let mut nodes = Vec::new();
    loop {
        match reader.read_event().unwrap() {
            Event::Start(e) | Event::Empty(e) if depth == 0 => {
                root = Some(String::from_utf8(e.name().as_ref().to_vec()).unwrap());
                depth += 1;
            }
            ev @ (Event::Start(_) | Event::Empty(_)) => {
                let (Event::Start(e) | Event::Empty(e)) = &ev else {
                    unreachable!()
                };
                assert_eq!(depth, 1, "nodes are children of the root");
                let attrs = e
                    .attributes()
                    .map(|a| {
                        let a = a.unwrap();
                        (
                            String::from_utf8(a.key.as_ref().to_vec()).unwrap(),
                            a.unescape_value().unwrap().into_owned(),
                        )
                    })
                    .collect();
                nodes.push(Node {
                    tag: String::from_utf8(e.name().as_ref().to_vec()).unwrap(),
                    attrs,
                });
                if matches!(ev, Event::Start(_)) {
                    depth += 1;
                }
            }
            Event::End(_) => depth -= 1,
            Event::Eof => break,
            _ => {}
        }
    }
    assert_eq!(depth, 0);
    assert_eq!(root.as_deref(), Some("MRML"));
    nodes
}

fn matrix(text: &str) -> Matrix4<f64> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(v.len(), 16);
    Matrix4::from_row_slice(&v)
}

struct Generated {
    dir: tempfile::TempDir,
    nodes: Vec<Node>,
    cfg: LiveConfig,
}

fn generate(cfg: LiveConfig) -> Generated {
    let dir = tempfile::tempdir().unwrap();
    let files = write_scene(dir.path(), &cfg).unwrap();
    assert_eq!(files.scene, dir.path().join(SCENE_MRML));
    let nodes = parse_scene(&std::fs::read_to_string(&files.scene).unwrap());
    Generated { dir, nodes, cfg }
}

impl Generated {
    fn by_id(&self) -> HashMap<&str, &Node> {
        self.nodes.iter().map(|n| (n.get("id"), n)).collect()
    }

    fn named(&self, tag: &str, name: &str) -> &Node {
        let found: Vec<&Node> = self
            .nodes
            .iter()
            .filter(|n| n.tag == tag && n.attrs.get("name").map(String::as_str) == Some(name))
            .collect();
        assert_eq!(found.len(), 1, "one {tag} named {name}");
        found[0]
    }

    /// The display node of the model whose transform is `transform_id`, other than the
    /// mock-up.
    fn model_on(&self, transform_id: &str) -> Vec<&Node> {
        self.nodes
            .iter()
            .filter(|n| n.tag == "Model" && n.reference("transform") == transform_id)
            .collect()
    }
}

#[test]
fn mockup_stl_is_closed_with_the_design_extent_and_marks() {
    let g = generate(live_sim());
    let mesh = read_stl(&g.dir.path().join(MOCKUP_STL));
    assert_closed_manifold(&mesh);
    assert!(signed_volume(&mesh) > 0.0, "normals point outwards");
    let p = points(&mesh);
    let (lo, hi) = bounds(&p);
    // Table 6.1: 100 × 100 mm block, 40 mm below the groove floor, towers up to 29 mm.
    let highest = fiducials().iter().map(|f| f.z).fold(f64::MIN, f64::max);
    assert_eq!(highest, 29.0);
    for (got, want) in [
        (lo, Point3::new(0.0, 0.0, -40.0)),
        (hi, Point3::new(100.0, 100.0, highest)),
    ] {
        assert!((got - want).norm() < TOL_MM, "{got} vs {want}");
    }
    // Each fiducial: the mark's apex MARK_DEPTH_MM below it and its rim around it on the
    // tower top; nothing else off the tower grid.
    let on_grid = |x: f64| {
        [
            0.0, 10.0, 18.0, 28.0, 36.0, 46.0, 54.0, 64.0, 72.0, 82.0, 90.0, 100.0,
        ]
        .iter()
        .any(|g| (x - g).abs() < TOL_MM)
    };
    let off_grid: Vec<&Point3<f64>> = p
        .iter()
        .filter(|q| !on_grid(q.x) || !on_grid(q.y))
        .collect();
    let f = fiducials();
    assert_eq!(f.len(), 36);
    let mut claimed = 0;
    for fid in &f {
        let apex = fid - Vector3::new(0.0, 0.0, MARK_DEPTH_MM);
        let near: Vec<&&Point3<f64>> = off_grid
            .iter()
            .filter(|q| (q.xy() - fid.xy()).norm() < 2.0 * MARK_RADIUS_MM)
            .collect();
        assert!(
            near.iter().any(|q| (***q - apex).norm() < TOL_MM),
            "apex of the mark of {fid}"
        );
        let rim = near
            .iter()
            .filter(|q| {
                (q.z - fid.z).abs() < TOL_MM
                    && ((q.xy() - fid.xy()).norm() - MARK_RADIUS_MM).abs() < TOL_MM
            })
            .count();
        assert_eq!(rim, 8, "rim of the mark of {fid}");
        // The deepest point of the mark is the apex.
        let deepest = near.iter().map(|q| q.z).fold(f64::MAX, f64::min);
        assert!((deepest - apex.z).abs() < TOL_MM);
        claimed += near.len();
    }
    assert_eq!(
        claimed,
        off_grid.len(),
        "only the 36 marks lie off the grid"
    );
}

#[test]
fn end_effector_stl_has_its_tip_at_the_origin() {
    let g = generate(live_sim());
    let mesh = read_stl(&g.dir.path().join(END_EFFECTOR_STL));
    assert_closed_manifold(&mesh);
    assert!(signed_volume(&mesh) > 0.0, "normals point outwards");
    let model = EndEffectorModel::of(&g.cfg.navigation);
    let length = g.cfg.navigation.tool_length_mm;
    assert_eq!(length, 100.0);
    let p = points(&mesh);
    let (lo, hi) = bounds(&p);
    // The tip: the one vertex at the top, on the axis at the origin.
    let top: Vec<&Point3<f64>> = p.iter().filter(|q| q.z > -TOL_MM).collect();
    assert_eq!(top.len(), 1);
    assert!(top[0].coords.norm() < TOL_MM, "tip at {}", top[0]);
    assert!(hi.z.abs() < TOL_MM);
    // The rod back along −z to the flange face, the flange disc behind it.
    assert!((lo.z + length + model.flange_thickness_mm).abs() < TOL_MM);
    let face: Vec<f64> = p
        .iter()
        .filter(|q| (q.z + length).abs() < TOL_MM)
        .map(|q| q.xy().coords.norm())
        .collect();
    assert!(
        face.iter()
            .any(|r| (r - model.rod_radius_mm).abs() < TOL_MM)
    );
    assert!(
        face.iter()
            .any(|r| (r - model.flange_radius_mm).abs() < TOL_MM)
    );
    assert!(
        p.iter()
            .all(|q| q.xy().coords.norm() <= model.flange_radius_mm + TOL_MM)
    );
}

#[test]
fn scene_wires_the_service_names() {
    let g = generate(live_sim());
    let by_id = g.by_id();
    // Every transform in the scene is one the service streams or receives.
    let service = [names::REFERENCE, names::CURRENT, names::TARGET];
    let transforms: Vec<&Node> = g
        .nodes
        .iter()
        .filter(|n| n.tag == "LinearTransform")
        .collect();
    assert_eq!(transforms.len(), 3);
    for t in &transforms {
        assert!(service.contains(&t.get("name")), "{}", t.get("name"));
        let m = matrix(t.get("matrixTransformToParent"));
        let r = m.fixed_view::<3, 3>(0, 0);
        assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
    }
    let reference = g.named("LinearTransform", names::REFERENCE);
    let current = g.named("LinearTransform", names::CURRENT);
    let target = g.named("LinearTransform", names::TARGET);
    // Reference and Current hang in the world (R); Target in Reference (a pose in M).
    assert!(!reference.references().contains_key("transform"));
    assert!(!current.references().contains_key("transform"));
    assert_eq!(target.reference("transform"), reference.get("id"));
    // The target opens 20 mm above fiducial 1, tool z into the model.
    let m = matrix(target.get("matrixTransformToParent"));
    let f1 = fiducials()[0];
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    assert!((t - (f1.coords + Vector3::new(0.0, 0.0, INITIAL_TARGET_STANDOFF_MM))).norm() < 1e-12);
    assert!((Vector3::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]) + Vector3::z()).norm() < 1e-12);
    // Target can be dragged: its display node shows the interaction handles, no scaling.
    let td = by_id[target.reference("display").as_str()];
    assert_eq!(td.tag, "TransformDisplayNode");
    assert_eq!(td.get("EditorVisibility"), "1");
    assert_eq!(td.get("EditorScalingEnabled"), "0");

    // The models: mock-up on Reference; the end-effector opaque on Current, half
    // transparent on Target; every file they name was written.
    let opacity = |model: &Node| -> f64 {
        by_id[model.reference("display").as_str()]
            .get("opacity")
            .parse()
            .unwrap()
    };
    let file = |model: &Node| -> String {
        let s = by_id[model.reference("storage").as_str()];
        assert_eq!(s.tag, "ModelStorage");
        assert_eq!(s.get("coordinateSystem"), "RAS");
        s.get("fileName").to_owned()
    };
    let on_reference = g.model_on(reference.get("id"));
    assert_eq!(on_reference.len(), 1);
    assert_eq!(file(on_reference[0]), MOCKUP_STL);
    assert_eq!(opacity(on_reference[0]), 1.0);
    let on_current = g.model_on(current.get("id"));
    assert_eq!(on_current.len(), 1);
    assert_eq!(file(on_current[0]), END_EFFECTOR_STL);
    assert_eq!(opacity(on_current[0]), 1.0);
    let on_target = g.model_on(target.get("id"));
    assert_eq!(on_target.len(), 1);
    assert_eq!(file(on_target[0]), END_EFFECTOR_STL);
    assert_eq!(opacity(on_target[0]), 0.5);
    for n in g.nodes.iter().filter(|n| n.tag == "ModelStorage") {
        let path = g.dir.path().join(n.get("fileName"));
        assert!(path.is_file(), "{} written", path.display());
        // And Slicer takes its coordinates as RAS (the header says so).
        let bytes = std::fs::read(&path).unwrap();
        let header = String::from_utf8_lossy(&bytes[..80]);
        assert!(header.contains("SPACE=RAS"), "{header}");
        assert!(!header.starts_with("solid"));
    }

    // Every reference names a node of the scene.
    for n in &g.nodes {
        for ids in n.references().values() {
            for id in ids {
                assert!(
                    by_id.contains_key(id.as_str()),
                    "{} refers to {id}",
                    n.get("id")
                );
            }
        }
    }

    // STATUS and the connector: a client of the [slicer] server, Reference, Current and
    // the status incoming, Target outgoing.
    let status = g.named("IGTLStatus", &g.cfg.navigation.status_name);
    let connectors: Vec<&Node> = g
        .nodes
        .iter()
        .filter(|n| n.tag == "IGTLConnector")
        .collect();
    assert_eq!(connectors.len(), 1);
    let c = connectors[0];
    assert_eq!(c.get("connectorType"), "CLIENT");
    assert_eq!(c.get("serverHostname"), "127.0.0.1");
    assert_eq!(c.get("serverPort"), "18944");
    let refs = c.references();
    let incoming: HashSet<&str> = refs["incoming"].iter().map(String::as_str).collect();
    // And the STATUS as text, the node Slicer shows (docs/slicer.md).
    let text = g.named("Text", names::STATUS_TEXT);
    let expected: HashSet<&str> = [
        reference.get("id"),
        current.get("id"),
        status.get("id"),
        text.get("id"),
    ]
    .into_iter()
    .collect();
    assert_eq!(incoming, expected);
    assert_eq!(refs["outgoing"], vec![target.get("id").to_owned()]);
}

#[test]
fn scene_follows_the_configuration() {
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml")).unwrap();
    let text = text
        .replace(
            "status_name = \"Navigation\"",
            "status_name = \"Nav <&> \\\"1\\\"\"",
        )
        .replace("port = 18944", "port = 0")
        .replace("tool_length_mm = 100.0", "tool_length_mm = 150.0");
    let cfg = LiveConfig::parse(&text, &workspace().join("config")).unwrap();
    assert_eq!(cfg.navigation.status_name, "Nav <&> \"1\"");
    let g = generate(cfg);
    g.named("IGTLStatus", "Nav <&> \"1\"");
    let c = g.nodes.iter().find(|n| n.tag == "IGTLConnector").unwrap();
    assert_eq!(c.get("serverPort"), "18944", "port 0: Slicer's default");
    let mesh = read_stl(&g.dir.path().join(END_EFFECTOR_STL));
    let (lo, _) = bounds(&points(&mesh));
    let model = EndEffectorModel::of(&g.cfg.navigation);
    assert!((lo.z + 150.0 + model.flange_thickness_mm).abs() < TOL_MM);

    // Without a Slicer link: no connector, the rest as before.
    let mut cfg = live_sim();
    cfg.devices.slicer = SlicerConfig::None;
    let g = generate(cfg);
    assert!(g.nodes.iter().all(|n| n.tag != "IGTLConnector"));
    g.named("LinearTransform", names::TARGET);
}

#[test]
fn the_slicerigt_preset_names_the_scene_and_an_override_wins() {
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml"))
        .unwrap()
        .replace(
            "status_name = \"Navigation\"",
            "status_name = \"Navigation\"\nnames = \"slicerigt\"",
        )
        + "\n[navigation.device_names]\ncurrent = \"NeedleTipToRas\"\n";
    let cfg = LiveConfig::parse(&text, &workspace().join("config")).unwrap();
    let g = generate(cfg);
    let reference = g.named("LinearTransform", "MockupToRas");
    let target = g.named("LinearTransform", "TargetToMockup");
    let current = g.named("LinearTransform", "NeedleTipToRas");
    assert_eq!(target.reference("transform"), reference.get("id"));
    let c = g.nodes.iter().find(|n| n.tag == "IGTLConnector").unwrap();
    let refs = c.references();
    assert!(refs["incoming"].iter().any(|i| i == current.get("id")));
    assert_eq!(refs["outgoing"], vec![target.get("id").to_owned()]);
    g.named("Text", names::STATUS_TEXT);
    // A name the wire cannot carry, or one shared by two roles, is refused by role.
    for (bad, role) in [
        ("target = \"TargetToTheMockupModel\"", "target"),
        ("target = \"MockupToRas\"", "reference and target"),
        ("go = \"Start\"", "go_name"),
    ] {
        let text = text.replace("current = \"NeedleTipToRas\"", bad);
        let e = LiveConfig::parse(&text, &workspace().join("config"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(role), "{bad}: {e}");
    }
}

#[test]
fn rewriting_replaces_the_files_and_leaves_no_temporary() {
    let cfg = live_sim();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("slicer");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join(SCENE_MRML), "old").unwrap();
    let first = write_scene(&out, &cfg).unwrap();
    let scene = std::fs::read(&first.scene).unwrap();
    write_scene(&out, &cfg).unwrap();
    assert_eq!(std::fs::read(&first.scene).unwrap(), scene, "deterministic");
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, [END_EFFECTOR_STL, MOCKUP_STL, SCENE_MRML]);
    // A file in the way of the directory: a typed error, nothing printed.
    let blocked = dir.path().join("file");
    std::fs::write(&blocked, "x").unwrap();
    let e = write_scene(&blocked.join("sub"), &cfg).unwrap_err();
    assert!(e.to_string().contains("cannot write"), "{e}");
}
