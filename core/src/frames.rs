//! The lab's coordinate frames (docs/lab.md, Frames) and a small graph that chains transforms.

use crate::error::{CoreError, Result};
use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;

/// A coordinate frame of the lab, named with the letters of docs/lab.md (Frames).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Frame {
    /// Tracker (camera system) frame.
    K,
    /// Mock-up model frame (CAD / Slicer model coordinates).
    M,
    /// The mock-up's own rigid-body marker.
    Mi,
    /// Pointer marker.
    I,
    /// Pointer tip.
    U,
    /// Robot base.
    R,
    /// Robot flange.
    F,
    /// Apparatus sphere on the flange.
    P,
    /// Virtual scene (Slicer RAS).
    V,
}

impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// Name of the transform `a_T_b` (maps coordinates in `b` into `a`).
pub fn transform_name(a: Frame, b: Frame) -> String {
    format!("{a}_T_{b}")
}

/// A set of known transforms between frames; any chain of them can be asked for.
#[derive(Debug, Clone, Default)]
pub struct FrameGraph {
    edges: HashMap<(Frame, Frame), Pose>,
}

impl FrameGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records `a_T_b` (and so, implicitly, `b_T_a`). Replaces an earlier `a_T_b` or `b_T_a`.
    pub fn insert(&mut self, a: Frame, b: Frame, a_t_b: Pose) {
        self.edges.remove(&(b, a));
        self.edges.insert((a, b), a_t_b);
    }

    /// Removes the link between `a` and `b` in either direction; true if there was one.
    pub fn remove(&mut self, a: Frame, b: Frame) -> bool {
        self.edges.remove(&(a, b)).is_some() | self.edges.remove(&(b, a)).is_some()
    }

    /// `a_T_b`, chained through the graph (breadth first, so the shortest chain).
    pub fn get(&self, a: Frame, b: Frame) -> Result<Pose> {
        if a == b {
            return Ok(Pose::identity());
        }
        // BFS from b towards a, carrying x_T_b.
        let mut seen: HashMap<Frame, Pose> = HashMap::from([(b, Pose::identity())]);
        let mut queue = std::collections::VecDeque::from([b]);
        while let Some(x) = queue.pop_front() {
            let x_t_b = seen[&x];
            for (&(p, q), &p_t_q) in &self.edges {
                let (next, next_t_x) = if q == x {
                    (p, p_t_q)
                } else if p == x {
                    (q, p_t_q.inverse())
                } else {
                    continue;
                };
                if seen.contains_key(&next) {
                    continue;
                }
                let next_t_b = next_t_x * x_t_b;
                if next == a {
                    return Ok(next_t_b);
                }
                seen.insert(next, next_t_b);
                queue.push_back(next);
            }
        }
        Err(CoreError::MissingTransform(transform_name(a, b)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};

    #[test]
    fn chains_and_names_missing_links() {
        let k_t_i = Pose::from(Isometry3::new(
            Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(0.1, 0.2, 0.3),
        ));
        let i_t_u = Pose::from(Isometry3::new(
            Vector3::new(0.0, 0.0, 150.0),
            Vector3::zeros(),
        ));
        let mut g = FrameGraph::new();
        g.insert(Frame::K, Frame::I, k_t_i);
        g.insert(Frame::I, Frame::U, i_t_u);
        let k_t_u = g.get(Frame::K, Frame::U).unwrap();
        assert!((k_t_u.iso.to_homogeneous() - (k_t_i * i_t_u).iso.to_homogeneous()).norm() < 1e-12);
        let u_t_k = g.get(Frame::U, Frame::K).unwrap();
        assert!((u_t_k * k_t_u).iso.translation.vector.norm() < 1e-12);
        assert_eq!(
            g.get(Frame::K, Frame::R),
            Err(CoreError::MissingTransform("K_T_R".into()))
        );
    }
}
