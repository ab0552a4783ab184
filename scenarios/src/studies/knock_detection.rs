//! Can a bumped camera be seen while tracking (issue 16, point 5; issue 27, point 4)?
//! Motive 1.7.2 has no continuous calibration; what NatNet 2.7 carries that a knock could
//! change is each rigid body's mean marker error. Each session: the wand-calibrated lab of a
//! seed, the mobile mock-up's marker Mi (`Reference`) standing in view, `before_s` of
//! tracking, then the `[broken_calibration]` camera turned by the knock angle about an axis
//! drawn per session (the software not told), then `after_s` more. Two detectors watch the
//! stream as the navigation service would, their settings fixed before this study ran:
//! - core's [`MeanErrorWatch`] (two-sided CUSUM on Mi's mean error);
//! - core's [`ClosedLoop`]: the robot's tool marker standing still where navigation puts it
//!   (one apparatus sphere `tool_above_mm` above the mock-up's corner fiducial, tracked as an
//!   unlabelled marker, the one nearest the prediction taken) against the prediction
//!   `K_T_R · R_T_F(q) · p_F`. The prediction is where a registration through this intact
//!   tracker maps the sphere (the sphere's position measured alone as §7 measures a grid
//!   point, 100 samples) plus the chain's static error at the tool, drawn per session
//!   (isotropic Gaussian with `chain_error_rms_mm` of 3-D RMS: the K_T_R registration's
//!   residual per grid point, thesis §7, FRE 0.350 mm; the twin's own robot_registration
//!   study gives 0.36–0.44 mm, docs/fidelity.md). Not modelled: K_T_R drift, the robot's
//!   repeatability and vibration while it stands (the sphere stands still in W; ±0.03 mm
//!   per pose would only move the standstill's reference once), latency between the robot's
//!   reading and the frame (irrelevant at a standstill), occlusion of the tool marker by the
//!   tool or the hand.
//!
//! Reported per knock angle, for each detector alone and for the two together (the first
//! alarm of either): how often it raises its alarm after the knock within `after_s` and
//! within `goal_within_s`, how long it took, and how often it raised one before the knock
//! (false alarms; angle 0 is the intact session).

use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::plots::{Plot, Series, Style};
use crate::stats::{mean, quantile_sorted};
use crate::study::{Context, Study};
use nalgebra::{Unit, Vector3};
use navtwin_core::closed_loop::{ClosedLoop, ClosedLoopSettings, LoopAlarm, LoopVerdict};
use navtwin_core::marker_error_watch::{MeanErrorWatch, WatchSettings};
use navtwin_core::{Tracker, TrackerFrame};
use navtwin_lab::LabError;
use navtwin_lab::bench::Optics;
use navtwin_lab::calibrated_tracker::{CalibratedTracker, CalibrationState};
use navtwin_lab::measure::MOCKUP_BODY;
use navtwin_lab::placement::{Mount, w_t_m};
use navtwin_lab::procedures::fiducials::MockupStation;
use navtwin_lab::robot_cell::APPARATUS_SPHERE_RADIUS_MM;
use navtwin_lab::seeds::{stage_rng, stage_seed};
use navtwin_sim::scene::Sphere;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Samples of one point of the robot registration (thesis §7: 100 a point).
const REGISTRATION_SAMPLES: usize = 100;

/// `kind = "knock_detection"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnockDetection {
    /// Sessions (labs, one per seed) per knock angle at full size.
    pub sessions: usize,
    /// Sessions at CI size.
    pub sessions_ci: usize,
    /// Knock angles (degrees); 0 is the intact session.
    pub angles_deg: Vec<f64>,
    /// Tracking before the knock (s; the watch's baseline is learned in its first second).
    pub before_s: f64,
    /// Tracking after the knock (s): an alarm later than this is a miss.
    pub after_s: f64,
    /// The goal's time to hold (s): detection within it is reported beside `after_s`'s.
    pub goal_within_s: f64,
    /// The tool marker's centre above the mock-up's corner fiducial (mm).
    pub tool_above_mm: f64,
    /// 3-D RMS of the calibrated chain's static error at the tool (mm), drawn per session.
    pub chain_error_rms_mm: f64,
    /// The watch (core's defaults unless given).
    #[serde(default)]
    pub watch: WatchSettings,
    /// The closed loop (core's defaults unless given).
    #[serde(default)]
    pub closed_loop: ClosedLoopSettings,
}

/// One session: each detector's alarm frame relative to the knock.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Session {
    /// Frames from the knock to the watch's alarm (negative before it; none: no alarm).
    watch_frame: Option<i64>,
    /// The same for the closed loop.
    closed_loop_frame: Option<i64>,
    /// Mean of Mi's mean error before and after the knock (mm).
    error_before_mm: f64,
    error_after_mm: f64,
    /// Mean length of the closed loop's residual before and after the knock (mm).
    residual_before_mm: f64,
    residual_after_mm: f64,
    /// Whether the closed loop's alarm was the band's (not the change rule's).
    band_alarm: bool,
    /// Fraction of frames in which the tool marker was seen.
    tool_seen: f64,
}

impl Session {
    /// The first alarm of either detector.
    fn either_frame(&self) -> Option<i64> {
        match (self.watch_frame, self.closed_loop_frame) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

/// One detector's record over the sessions of one angle.
struct Detection {
    /// Sessions with an alarm after the knock within `after_s` (%).
    detected_pct: f64,
    /// … within the goal's time (%).
    within_goal_pct: f64,
    /// Sessions with an alarm before the knock (%).
    false_alarm_pct: f64,
    /// Time from the knock to the alarm, median and 95th percentile (ms; NaN: none).
    p50_ms: f64,
    p95_ms: f64,
}

impl Detection {
    /// The record of alarm frames (relative to the knock) at `rate_hz`.
    fn of(frames: &[Option<i64>], rate_hz: f64, goal_s: f64) -> Self {
        let n = frames.len().max(1) as f64;
        let before = frames.iter().filter(|f| f.is_some_and(|f| f < 0)).count();
        let mut delays_ms: Vec<f64> = frames
            .iter()
            .filter_map(|f| f.filter(|f| *f >= 0))
            .map(|f| f as f64 * 1000.0 / rate_hz)
            .collect();
        delays_ms.sort_by(f64::total_cmp);
        let within = delays_ms.iter().filter(|d| **d <= goal_s * 1000.0).count();
        let q = |p: f64| {
            if delays_ms.is_empty() {
                f64::NAN
            } else {
                quantile_sorted(&delays_ms, p)
            }
        };
        Self {
            detected_pct: 100.0 * delays_ms.len() as f64 / n,
            within_goal_pct: 100.0 * within as f64 / n,
            false_alarm_pct: 100.0 * before as f64 / n,
            p50_ms: q(0.5),
            p95_ms: q(0.95),
        }
    }
}

impl KnockDetection {
    fn rate_hz(&self, ctx: &Context) -> f64 {
        ctx.scenario.params.tracker.frame_rate_hz
    }

    /// Every angle's session on one lab (its wanding, Mi's placement and definition).
    fn lab_sessions(&self, ctx: &Context, seed: u64) -> Result<Vec<Session>> {
        let params = &ctx.scenario.params;
        let lab = CalibratedTracker::new(params, CalibrationState::Wand, seed)?;
        let mockup = params.cnc_mockup(stage_seed(seed, "mockup"));
        let station = MockupStation::place(Optics::Sim(&lab), mockup, Mount::Mobile, seed)?;
        let reference = station.reference.clone().ok_or_else(|| {
            ScenarioError::invalid("study", "the mobile mount defines no marker Mi")
        })?;
        let corner = station
            .mockup
            .nominal
            .fiducials
            .first()
            .copied()
            .ok_or_else(|| {
                ScenarioError::invalid("study", "the mock-up has no fiducial to stand the tool at")
            })?;
        let tool_w = w_t_m(station.mount) * (corner + Vector3::new(0.0, 0.0, self.tool_above_mm));
        // Where the registered chain puts the tool marker in K at this pose, as K_T_R was
        // measured: the intact tracker's own §7 measurement of the sphere standing there. K_T_R
        // is registered through this tracker, so it maps R into the tracker's K (not the
        // wanding's K_T_W, whose gauge at camera 0 is mm off in the volume); what it gets
        // wrong at one point is its residual there, drawn per session below.
        let registered_k = lab
            .measure_single_marker(
                tool_w,
                APPARATUS_SPHERE_RADIUS_MM,
                REGISTRATION_SAMPLES,
                seed,
                "knock/tool/registered",
            )?
            .mean;
        let mut axis_rng = stage_rng(seed, "knock/axis");
        self.angles_deg
            .iter()
            .map(|angle| {
                let axis = Unit::new_normalize(Vector3::new(
                    axis_rng.random::<f64>() - 0.5,
                    axis_rng.random::<f64>() - 0.5,
                    axis_rng.random::<f64>() - 0.5,
                ));
                let mut chain_rng = stage_rng(seed, &format!("knock/chain/{angle}"));
                let sigma = self.chain_error_rms_mm / 3f64.sqrt();
                let chain_error = Vector3::from_fn(|_, _| {
                    let z: f64 = StandardNormal.sample(&mut chain_rng);
                    z * sigma
                });
                let predicted = registered_k + chain_error;
                let mut scene = MockupStation::marker_scene(&station.mockup, station.mount);
                scene.fixed.push(Sphere {
                    center: tool_w,
                    radius_mm: APPARATUS_SPHERE_RADIUS_MM,
                });
                // The scene itself, not a Stage: the stage films a standing tool's own
                // spheres only, and here nothing moves.
                let mut tracker =
                    lab.tracker(scene, stage_seed(seed, &format!("knock/session/{angle}")))?;
                tracker
                    .define_rigid_body(reference.clone())
                    .map_err(LabError::from)?;
                let rate = tracker.frame_rate_hz();
                let frames = |s: f64| (s * rate).round() as usize;
                let mut watch = MeanErrorWatch::new(self.watch)
                    .map_err(|e| ScenarioError::invalid("study.watch", e.to_string()))?;
                let mut closed = ClosedLoop::new(self.closed_loop)
                    .map_err(|e| ScenarioError::invalid("study.closed_loop", e.to_string()))?;
                let mut s = Session {
                    watch_frame: None,
                    closed_loop_frame: None,
                    error_before_mm: f64::NAN,
                    error_after_mm: f64::NAN,
                    residual_before_mm: f64::NAN,
                    residual_after_mm: f64::NAN,
                    band_alarm: false,
                    tool_seen: 0.0,
                };
                let mut seen = 0usize;
                // Mean marker errors and closed-loop residual lengths of one stretch.
                let mut run = |tracker: &mut dyn Tracker,
                               n: usize,
                               offset: i64|
                 -> Result<(f64, f64)> {
                    let (mut errors, mut residuals) = (vec![], vec![]);
                    for i in 0..n {
                        let f: TrackerFrame = tracker
                            .next_frame()
                            .map_err(|e| ScenarioError::invalid("tracker", e.to_string()))?;
                        let at = Some(i as i64 - offset);
                        if let Some(b) = f.body(MOCKUP_BODY).filter(|b| b.tracking_valid) {
                            errors.push(b.mean_error_mm);
                            if watch.observe(b.mean_error_mm).is_some() && s.watch_frame.is_none() {
                                s.watch_frame = at;
                            }
                        }
                        let nearest = f.unlabelled.iter().min_by(|a, b| {
                            (*a - predicted).norm().total_cmp(&(*b - predicted).norm())
                        });
                        if let Some(measured) = nearest {
                            seen += 1;
                            residuals.push((measured - predicted).norm());
                            match closed.observe(measured, &predicted, true) {
                                LoopVerdict::Alarm(alarm) if s.closed_loop_frame.is_none() => {
                                    s.closed_loop_frame = at;
                                    s.band_alarm = matches!(alarm, LoopAlarm::OutsideBand { .. });
                                }
                                _ => {}
                            }
                        }
                    }
                    Ok((mean(&errors), mean(&residuals)))
                };
                let before_n = frames(self.before_s);
                let (error_before_mm, residual_before_mm) =
                    run(&mut tracker, before_n, before_n as i64)?;
                if *angle > 0.0 {
                    let knocked = lab
                        .truth
                        .bumped(
                            params.broken_calibration.camera,
                            axis.into_inner() * angle.to_radians(),
                            Vector3::zeros(),
                        )
                        .map_err(LabError::from)?;
                    tracker.set_true_rig(&knocked).map_err(LabError::from)?;
                }
                let after_n = frames(self.after_s);
                let (error_after_mm, residual_after_mm) = run(&mut tracker, after_n, 0)?;
                s.error_before_mm = error_before_mm;
                s.error_after_mm = error_after_mm;
                s.residual_before_mm = residual_before_mm;
                s.residual_after_mm = residual_after_mm;
                s.tool_seen = seen as f64 / (before_n + after_n).max(1) as f64;
                Ok(s)
            })
            .collect()
    }
}

impl Study for KnockDetection {
    /// Checks the angles, times, the tool's placement and both detectors.
    fn validate(&self) -> Result<()> {
        let finite = self
            .angles_deg
            .iter()
            .all(|a| navtwin_core::finite::is_non_negative(*a));
        let positive = navtwin_core::finite::is_positive;
        if self.sessions == 0
            || self.sessions_ci == 0
            || self.angles_deg.is_empty()
            || !finite
            || !positive(self.before_s)
            || !positive(self.after_s)
            || !positive(self.goal_within_s)
            || !positive(self.tool_above_mm)
            || !navtwin_core::finite::is_non_negative(self.chain_error_rms_mm)
        {
            return Err(ScenarioError::invalid(
                "study",
                "sessions ≥ 1, angles ≥ 0, positive before_s, after_s, goal_within_s, \
                 tool_above_mm and chain_error_rms_mm ≥ 0 are needed",
            ));
        }
        self.watch
            .validate()
            .map_err(|e| ScenarioError::invalid("study.watch", e.to_string()))?;
        self.closed_loop
            .validate()
            .map_err(|e| ScenarioError::invalid("study.closed_loop", e.to_string()))
    }

    /// Runs every session of every angle (sessions in parallel).
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let n = ctx.size.pick(self.sessions, self.sessions_ci);
        let per_seed: Vec<Vec<Session>> = (0..n)
            .into_par_iter()
            .map(|i| self.lab_sessions(ctx, stage_seed(ctx.seed, &format!("knock/lab/{i}"))))
            .collect::<Result<_>>()?;
        let rate = self.rate_hz(ctx);
        let mut out = Outcome::default();
        let mut rows = vec![];
        let (mut watch_curve, mut loop_curve, mut either_curve) = (vec![], vec![], vec![]);
        for (a, angle) in self.angles_deg.iter().enumerate() {
            let sessions: Vec<Session> = per_seed.iter().map(|s| s[a]).collect();
            let of = |f: fn(&Session) -> Option<i64>| {
                let frames: Vec<Option<i64>> = sessions.iter().map(f).collect();
                Detection::of(&frames, rate, self.goal_within_s)
            };
            let watch = of(|s| s.watch_frame);
            let closed = of(|s| s.closed_loop_frame);
            let either = of(Session::either_frame);
            let average =
                |f: fn(&Session) -> f64| mean(&sessions.iter().map(f).collect::<Vec<_>>());
            let band_alarms = sessions.iter().filter(|s| s.band_alarm).count();
            let tag = format!("{angle}").replace('.', "p");
            if *angle > 0.0 {
                out.metric(format!("knock_{tag}_detected_pct"), watch.detected_pct);
                out.metric(
                    format!("closed_loop_knock_{tag}_detected_pct"),
                    closed.detected_pct,
                );
                out.metric(
                    format!("closed_loop_knock_{tag}_detected_goal_pct"),
                    closed.within_goal_pct,
                );
                out.metric(
                    format!("closed_loop_or_watch_knock_{tag}_detected_goal_pct"),
                    either.within_goal_pct,
                );
                watch_curve.push((*angle, watch.detected_pct));
                loop_curve.push((*angle, closed.detected_pct));
                either_curve.push((*angle, either.detected_pct));
            }
            out.metric(
                format!("knock_{tag}_false_alarm_pct"),
                watch.false_alarm_pct,
            );
            out.metric(
                format!("closed_loop_knock_{tag}_false_alarm_pct"),
                closed.false_alarm_pct,
            );
            out.metric(
                format!("closed_loop_or_watch_knock_{tag}_false_alarm_pct"),
                either.false_alarm_pct,
            );
            let mut row = vec![num(*angle), n.to_string()];
            for d in [&watch, &closed, &either] {
                row.extend([
                    num(d.detected_pct),
                    num(d.within_goal_pct),
                    num(d.false_alarm_pct),
                    num(d.p50_ms),
                    num(d.p95_ms),
                ]);
            }
            row.extend([
                num(average(|s| s.error_before_mm)),
                num(average(|s| s.error_after_mm)),
                num(average(|s| s.residual_before_mm)),
                num(average(|s| s.residual_after_mm)),
                band_alarms.to_string(),
                num(average(|s| s.tool_seen)),
            ]);
            rows.push(row);
        }
        let header: Vec<String> = ["knock_deg", "sessions"]
            .into_iter()
            .map(String::from)
            .chain(
                ["", "closed_loop_", "closed_loop_or_watch_"]
                    .iter()
                    .flat_map(|p| {
                        [
                            "detected_pct",
                            "detected_within_goal_pct",
                            "false_alarm_before_knock_pct",
                            "time_to_hold_p50_ms",
                            "time_to_hold_p95_ms",
                        ]
                        .map(|c| format!("{p}{c}"))
                    }),
            )
            .chain(
                [
                    "mi_mean_error_before_mm",
                    "mi_mean_error_after_mm",
                    "closed_loop_residual_before_mm",
                    "closed_loop_residual_after_mm",
                    "closed_loop_band_alarms",
                    "closed_loop_tool_seen_fraction",
                ]
                .map(String::from),
            )
            .collect();
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        out.table("knock_detection", &header, rows);
        let series = |label: &str, points| Series {
            label: format!("{label}, {n} sessions per angle"),
            points,
            style: Style::Line,
        };
        out.plots.push(Plot::Lines {
            name: "knock_detection".into(),
            title: "Knocked camera seen by Mi's mean marker error (CUSUM) and the closed loop"
                .into(),
            x_label: "knock (degrees)".into(),
            y_label: "sessions with an alarm after the knock (%)".into(),
            series: vec![
                series("mean-error watch", watch_curve),
                series("closed loop", loop_curve),
                series("either", either_curve),
            ],
            marks: vec![],
        });
        out.notes.push(format!(
            "A knocked camera is seen through each body's mean marker error (NatNet 2.7) and \
             through the closed loop (the tool marker against K_T_R·FK(q)·p_F at a \
             standstill). The watch (two-sided CUSUM, k = {} σ, h = {} σ, baseline {} frames, \
             limit {} mm) and the closed loop (band {} mm, change ≥ {} mm and {} σ, {} frames) \
             were set before this study ran. The chain's static error at the tool: {} mm 3-D \
             RMS per session (K_T_R's FRE, thesis §7); not modelled: K_T_R drift, robot \
             repeatability and vibration while standing, occlusion of the tool marker. \
             Navigation error passes 1 mm from a knock of about 0.06° on (docs/fidelity.md, \
             the fault test's rule).",
            self.watch.k_sigma,
            self.watch.h_sigma,
            self.watch.baseline_frames,
            self.watch.absolute_max_mm,
            self.closed_loop.band_mm,
            self.closed_loop.change_mm,
            self.closed_loop.change_sigmas,
            self.closed_loop.frames,
            self.chain_error_rms_mm,
        ));
        Ok(out)
    }
}
