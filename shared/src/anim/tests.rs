//! Statistics of long generated runs against the literature (`FACTS.md`), the real recordings in
//! `tests/data`, and the importers' error messages.

use glam::{Quat, Vec2, Vec3};

use super::arkit::{LiveLinkOptions, parse_live_link_csv};
use super::binocular::{EyeGeometry, VorConfig};
use super::blink::{BlinkCause, BlinkConfig, BlinkContext, BlinkModel};
use super::driver::{DriverConfig, DriverEvent, FixationConfig, GazeDriver, SaccadeEvent, SaccadeKind};
use super::error::{ImportError, ImportErrorKind};
use super::keyframes::{Channel, parse_keyframes};
use super::tracker::{SampleStatus, TrackerOptions, parse_tracker};
use super::{AnimFrame, Animator};
use crate::gaze::Eye;

/// A text file of the repository's test data (`tests/data`).
fn data(rel: &str) -> String {
    gazeskin_test_data::read_to_string(rel)
}

/// Least-squares line `y = a + b x`.
fn fit_line(xs: &[f64], ys: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    let b = sxy / sxx;
    (my - b * mx, b)
}

fn skewness(xs: &[f64]) -> f64 {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let m2 = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    let m3 = xs.iter().map(|x| (x - m).powi(3)).sum::<f64>() / n;
    m3 / m2.powf(1.5)
}

fn saccades(events: &[DriverEvent]) -> Vec<SaccadeEvent> {
    events.iter().filter_map(|e| if let DriverEvent::Saccade(s) = e { Some(*s) } else { None }).collect()
}

fn quiet_config() -> DriverConfig {
    DriverConfig { fixation: FixationConfig::steady(), blink: None, ..DriverConfig::default() }
}

/// Steady fixation with the default blinks.
fn blinking_config() -> DriverConfig {
    DriverConfig { fixation: FixationConfig::steady(), ..DriverConfig::default() }
}

#[test]
fn main_sequence_over_an_hour_of_free_viewing() {
    let mut d = GazeDriver::new(DriverConfig::default(), 11);
    d.set_record_events(true);
    let mut events = Vec::new();
    // One hour at 60 frames a second (the driver steps internally at 5 ms).
    for _ in 0..(3600 * 60) {
        d.advance(1.0 / 60.0);
        events.extend(d.take_events());
    }
    let all = saccades(&events);
    let big: Vec<_> = all.iter().filter(|s| s.kind != SaccadeKind::Micro).collect();
    let micro: Vec<_> = all.iter().filter(|s| s.kind == SaccadeKind::Micro).collect();
    let (xs, ys): (Vec<f64>, Vec<f64>) = big.iter().map(|s| (s.amplitude_deg as f64, s.duration_s as f64)).unzip();
    let (intercept_s, slope_s) = fit_line(&xs, &ys);
    let rate = big.len() as f64 / 3600.0;
    let micro_rate = micro.len() as f64 / 3600.0;
    let max_amp = xs.iter().cloned().fold(0.0, f64::max);
    println!(
        "1 h free viewing: {} saccades ({rate:.2}/s, up to {max_amp:.1} deg), {} microsaccades ({micro_rate:.2}/s); \
         D = {:.1} ms + {:.2} ms/deg A",
        big.len(),
        micro.len(),
        intercept_s * 1e3,
        slope_s * 1e3
    );
    // FACTS: D0 20 to 30 ms, d 2 to 2.7 ms/deg.
    assert!((0.020..=0.030).contains(&intercept_s), "{intercept_s}");
    assert!((0.0020..=0.0027).contains(&slope_s), "{slope_s}");
    // FACTS: peak velocity 473 (1 - exp(-A/7.8)) deg/s; the profile family reaches it for 0.1 to 60 degrees,
    // so the planned peaks match to float precision.
    for s in &all {
        let want = 473.0 * (1.0 - (-s.amplitude_deg / 7.8).exp());
        assert!((s.peak_velocity_deg_s / want - 1.0).abs() < 1e-3, "{s:?}");
        assert!((0.02..=0.2).contains(&s.duration_s), "FACTS: durations 20 to 200 ms: {s:?}");
    }
    // FACTS: about 3 saccades a second in free viewing. Fixations average 0.33 s plus the saccade itself and
    // a few corrective saccades: 2.5 to 3.5 a second.
    assert!((2.5..=3.5).contains(&rate), "{rate}");
    // FACTS: microsaccades 0.1 to 1 degree, 1 to 2 a second. They happen only while fixating (about 85 % of
    // the time), so the overall rate is a little below the configured 1.5/s.
    // (1e-4: the float rounding of a clamped amplitude turned into a vector and back.)
    assert!(micro.iter().all(|s| (0.1 - 1e-4..=1.0 + 1e-4).contains(&s.amplitude_deg)));
    assert!((1.0..=2.0).contains(&micro_rate), "{micro_rate}");
    let median = {
        let mut a: Vec<f32> = micro.iter().map(|s| s.amplitude_deg).collect();
        a.sort_by(f32::total_cmp);
        a[a.len() / 2]
    };
    assert!(median <= 0.5, "FACTS: typically 0.5 degrees or less: {median}");
}

#[test]
fn saccade_trace_has_the_planned_duration_and_peak_velocity() {
    // The rendered motion, not only the plan: sample the line of sight at 1 kHz for 10 minutes and measure
    // each isolated saccade's peak velocity and the time it takes from 1 % to 99 % of its amplitude.
    let mut d = GazeDriver::new(
        DriverConfig {
            fixation: FixationConfig { drift_deg_per_sqrt_s: 0.0, ..FixationConfig::default() },
            ..quiet_config()
        },
        5,
    );
    d.set_record_events(true);
    let dt = 0.001f64;
    let mut trace = vec![d.line_of_sight_deg()];
    let mut events = Vec::new();
    for _ in 0..600_000 {
        d.advance(dt as f32);
        trace.push(d.line_of_sight_deg());
        events.extend(d.take_events());
    }
    let all = saccades(&events);
    let (mut amps, mut durs) = (Vec::new(), Vec::new());
    for (k, s) in all.iter().enumerate() {
        let next = all.get(k + 1).map_or(f64::INFINITY, |n| n.start_s);
        if s.amplitude_deg < 2.0 || next < s.start_s + s.duration_s as f64 + 0.01 {
            continue;
        }
        let i0 = (s.start_s / dt).round() as usize;
        let i1 = ((s.start_s + s.duration_s as f64) / dt).round() as usize + 2;
        let (from, to) = (trace[i0.saturating_sub(1)], trace[i1.min(trace.len() - 1)]);
        let peak = (i0..i1).map(|i| (trace[i + 1] - trace[i]).length() / dt as f32).fold(0.0, f32::max);
        // 1 ms differences average the velocity over 1 ms: within 2 % of the peak for these amplitudes.
        assert!((peak / s.peak_velocity_deg_s - 1.0).abs() < 0.02, "{s:?} measured {peak}");
        let frac = |p: Vec2| ((p - from).dot(to - from) / (to - from).length_squared()) as f64;
        let start = (i0 - 1..i1).find(|&i| frac(trace[i]) > 0.01).unwrap();
        let end = (i0 - 1..i1).find(|&i| frac(trace[i]) > 0.99).unwrap();
        amps.push(s.amplitude_deg as f64);
        durs.push((end - start) as f64 * dt);
    }
    let (intercept_s, slope_s) = fit_line(&amps, &durs);
    println!(
        "measured on the trace ({} saccades, 1 % to 99 % of the amplitude): D = {:.1} ms + {:.2} ms/deg A",
        amps.len(),
        intercept_s * 1e3,
        slope_s * 1e3
    );
    // 1 % to 99 % leaves out the profile's tails, about 12 % of the duration for these shapes, so the measured
    // line lies below FACTS' (20 to 30 ms, 2 to 2.7 ms/deg) by up to that share.
    assert!(amps.len() > 300);
    assert!((0.020 * 0.85..=0.030).contains(&intercept_s), "{intercept_s}");
    assert!((0.0020 * 0.85..=0.0027).contains(&slope_s), "{slope_s}");
}

#[test]
fn blink_statistics_over_an_hour_at_rest() {
    let config = BlinkConfig::default();
    assert_eq!(config, BlinkConfig::for_context(BlinkContext::Rest));
    let mut m = BlinkModel::new(config, 21);
    // Sample the closing-factor curve at 500 Hz for one hour and find the blinks in it.
    let dt = 0.002;
    let (mut starts, mut ends, mut closed_at) = (Vec::new(), Vec::new(), Vec::new());
    let mut in_blink = false;
    for i in 0..(3600 * 500) {
        let t = i as f64 * dt;
        let c = m.sample_at(t).closing[0];
        assert!((0.0..=1.0).contains(&c), "closing factor {c} at {t} s");
        if !in_blink && c < 1.0 {
            in_blink = true;
            starts.push(t - dt);
            closed_at.push(None);
        }
        if in_blink && c == 0.0 && closed_at.last() == Some(&None) {
            *closed_at.last_mut().unwrap() = Some(t);
        }
        if in_blink && c >= 1.0 {
            in_blink = false;
            ends.push(t);
        }
    }
    let n = ends.len();
    let rate = starts.len() as f64 / 60.0;
    // Durations: each measured to within one 2 ms sample at either end.
    for k in 0..n {
        let total = ends[k] - starts[k];
        assert!((0.25 - 0.004..=0.40 + 0.004).contains(&total), "FACTS: 250 to 400 ms: {total}");
        let closing = closed_at[k].unwrap() - starts[k];
        assert!((0.08 - 0.004..=0.10 + 0.004).contains(&closing), "FACTS: closing 80 to 100 ms: {closing}");
    }
    // Gaps from the end of one blink to the next start: doubles are the short ones (20 to 100 ms; the model
    // keeps other blinks at least 0.5 s apart).
    let gaps: Vec<f64> = (1..n).map(|k| starts[k] - ends[k - 1]).collect();
    let doubles = gaps.iter().filter(|g| **g < 0.3).count();
    let share = doubles as f64 / (n - doubles) as f64;
    let episode_starts: Vec<f64> = (0..n).filter(|&k| k == 0 || gaps[k - 1] >= 0.3).map(|k| starts[k]).collect();
    let intervals: Vec<f64> = episode_starts.windows(2).map(|w| w[1] - w[0]).collect();
    let skew = skewness(&intervals);
    println!(
        "1 h of blinks: {n} ({rate:.1}/min), double share {share:.3}, interval mean {:.2} s skewness {skew:.2}",
        intervals.iter().sum::<f64>() / intervals.len() as f64
    );
    // FACTS: about 17 a minute at rest (Bentivoglio et al. 1997). About 890 episodes with a coefficient of
    // variation near 0.65 give a standard error of about 2.2 % on the rate; 10 % is over four of them.
    assert!((15.3..=18.7).contains(&rate), "{rate}");
    // FACTS (TalkingHead): 15 % double blinks; binomial standard error about 1.2 points with 890 episodes.
    assert!((0.10..=0.20).contains(&share), "{share}");
    // FACTS: right-skewed intervals. The log-normal with sigma 0.6 has skewness 2.3; the sample's is noisy
    // (heavy tail) but clearly positive.
    assert!(skew > 1.0, "{skew}");
}

/// Spontaneous blinks a minute of a driver fixating a still target for `minutes` in `context` (no large
/// gaze shifts, so no gaze-shift blinks), counted from its events.
fn driver_blink_rate(context: BlinkContext, minutes: f64, seed: u64) -> f64 {
    let mut d = GazeDriver::new(blinking_config(), seed);
    d.set_blink_context(context);
    d.set_record_events(true);
    d.look_at(Vec3::new(0.0, 0.0, 600.0));
    let mut n = 0usize;
    for _ in 0..(minutes * 60.0) as usize {
        d.advance(1.0);
        n += d.take_events().iter().filter(|e| matches!(e, DriverEvent::Blink(_))).count();
    }
    n as f64 / minutes
}

#[test]
fn blink_rate_follows_the_context() {
    // Bentivoglio et al. 1997 (FACTS): 17 at rest, 26 in conversation, 4.5 reading; screen work 7. Two hours
    // per context: at 4.5 a minute that is about 470 episodes, a standard error of about 3 % on the rate
    // (coefficient of variation of the intervals near 0.65); 12 % is four of them.
    for context in BlinkContext::ALL {
        let rate = driver_blink_rate(context, 120.0, 5);
        let want = context.rate_per_min() as f64;
        println!("{}: {rate:.2} blinks a minute (want {want})", context.name());
        assert!((rate / want - 1.0).abs() < 0.12, "{}: {rate:.2} a minute, want {want}", context.name());
        assert_eq!(BlinkContext::try_from_name(context.name()), Some(context));
    }
    // Switching mid-way: the rate after the switch is the new context's (one hour: 270 blinks, 12 %).
    let mut d = GazeDriver::new(blinking_config(), 9);
    d.set_record_events(true);
    d.look_at(Vec3::new(0.0, 0.0, 600.0));
    d.advance(5.0);
    d.set_blink_context(BlinkContext::Reading);
    d.take_events();
    let mut n = 0;
    for _ in 0..3600 {
        d.advance(1.0);
        n += d.take_events().iter().filter(|e| matches!(e, DriverEvent::Blink(_))).count();
    }
    assert!((n as f64 / 60.0 / 4.5 - 1.0).abs() < 0.12, "{n} blinks in an hour after switching to reading");
}

#[test]
fn large_gaze_shifts_bring_blinks_with_the_configured_probability() {
    let config = BlinkConfig { rate_per_min: 0.01, ..BlinkConfig::default() };
    let mut m = BlinkModel::new(config, 4);
    m.set_record_events(true);
    let n = 2000;
    for i in 0..n {
        let t = i as f64 * 2.0;
        // Every other shift is below FACTS' 25 degrees and must not blink.
        m.notify_gaze_shift(t, if i % 2 == 0 { 30.0 } else { 24.0 });
        m.sample_at(t + 1.0);
    }
    let ev = m.take_events();
    let shift: Vec<_> = ev.iter().filter(|e| e.cause == BlinkCause::GazeShift).collect();
    assert!(shift.iter().all(|e| ((e.start_s / 2.0).round() as usize).is_multiple_of(2)));
    let p = shift.len() as f64 / (n / 2) as f64;
    // Binomial standard error with 1000 shifts: 1.5 points; 5 points is over three.
    assert!((p - config.gaze_shift_probability as f64).abs() < 0.05, "{p}");
}

fn fixation_error_deg(frame: &AnimFrame, geometry: &EyeGeometry, target_mm: Vec3) -> f32 {
    Eye::BOTH
        .iter()
        .map(|&eye| {
            let centre = geometry.head_to_world(frame.head_rotation, geometry.eye_centres_mm[eye.idx()]);
            frame.line_of_sight_world(eye).angle_between(target_mm - centre).to_degrees()
        })
        .fold(0.0, f32::max)
}

/// Turns the head by yaw `amplitude_deg * sin(2 pi f t)` for `turn_s`, then holds it; returns the largest
/// fixation error during the turn over the bound head speed x latency, and the largest error from
/// `latency + settle_s` after the stop on.
fn vor_run(vor: VorConfig, settle_s: f64) -> (f32, f32) {
    let config = DriverConfig { vor, ..quiet_config() };
    let g = config.geometry;
    let target = Vec3::new(0.0, 0.0, 600.0);
    let mut d = GazeDriver::new(config, 1);
    d.look_at(target);
    let dt = 0.001;
    let (amplitude_deg, f_hz, turn_s) = (20.0f64, 0.5, 2.0);
    let yaw = |t: f64| (amplitude_deg * (std::f64::consts::TAU * f_hz * t.min(turn_s)).sin()).to_radians();
    // Settle on the target first.
    for _ in 0..1000 {
        d.advance(dt as f32);
    }
    let (mut worst_ratio, mut after) = (0.0f32, 0.0f32);
    for i in 0..4000 {
        let t = i as f64 * dt;
        d.set_head_rotation(Quat::from_rotation_y(yaw(t) as f32));
        d.advance(dt as f32);
        let e = fixation_error_deg(d.frame(), &g, target);
        if t < turn_s {
            let speed_deg_s = amplitude_deg * std::f64::consts::TAU * f_hz;
            // Head speed times latency, plus a 0.05-degree allowance for the 1 ms sampling and the parallax of
            // the eyes moving with the head.
            let bound = (speed_deg_s * vor.latency_s as f64 + 0.05) as f32;
            worst_ratio = worst_ratio.max(e / bound);
        } else if t > turn_s + vor.latency_s as f64 + settle_s {
            after = after.max(e);
        }
    }
    (worst_ratio, after)
}

#[test]
fn vor_keeps_the_fixation_error_small_after_the_latency() {
    // FACTS: gain about 1 while fixating in the light, latency 6 to 15 ms.
    let (ratio, after) = vor_run(VorConfig::default(), 0.002);
    println!("VOR gain 1: error up to {ratio:.2} x (head speed x latency + 0.05 deg), {after:.4} deg after the stop");
    assert!(ratio <= 1.0, "{ratio}");
    assert!(after < 0.02, "{after}");
    // Without the reflex the eyes would turn with the head: 20 degrees off the target.
    let (ratio0, _) = vor_run(VorConfig { gain: 0.0, visual_time_constant_s: 0.0, ..VorConfig::default() }, 0.0);
    assert!(ratio0 > 10.0, "{ratio0}");
    // FACTS: gain 0.61 to 0.83 for very fast rotations; the visual loop (80 to 150 ms) and corrective
    // saccades remove the rest: small again half a second after the stop.
    let (_, after_low) = vor_run(VorConfig { gain: 0.7, ..VorConfig::default() }, 0.5);
    assert!(after_low < 0.5, "{after_low}");
}

fn pursuit_run(speed_deg_s: f32) -> (f32, f32, usize) {
    let mut d = GazeDriver::new(quiet_config(), 2);
    d.set_record_events(true);
    let dt = 0.002;
    let cyc = d.config().geometry.cyclopean_mm();
    let at = |t: f32| cyc + 600.0 * crate::fick::gaze_direction((-20.0 + speed_deg_s * t).to_radians(), 0.0);
    d.look_at(at(0.0));
    for _ in 0..500 {
        d.advance(dt);
    }
    let (mut worst_error, mut velocities) = (0.0f32, Vec::new());
    let mut last = d.line_of_sight_deg();
    let mut catch_ups = 0;
    for i in 0..1000 {
        let t = i as f32 * dt;
        d.look_at(at(t));
        d.advance(dt);
        let now = d.line_of_sight_deg();
        let in_saccade = d.take_events().iter().any(|e| matches!(e, DriverEvent::Saccade(_)));
        if t > 0.6 {
            worst_error = worst_error.max((-20.0 + speed_deg_s * t - now.x).abs());
            velocities.push((now.x - last.x) / dt);
        }
        catch_ups += usize::from(in_saccade);
        last = now;
    }
    velocities.sort_by(f32::total_cmp);
    (velocities[velocities.len() / 2], worst_error, catch_ups)
}

#[test]
fn smooth_pursuit_follows_slow_targets_and_catches_up_with_fast_ones() {
    // FACTS: pursuit follows targets up to about 30 deg/s with gain near 1.
    let (v, err, _) = pursuit_run(15.0);
    println!("pursuit at 15 deg/s: median eye velocity {v:.2} deg/s, error up to {err:.2} deg");
    assert!((v / 15.0 - 1.0).abs() < 0.05, "{v}");
    // The saccade threshold (1 degree) plus the overshoot of a catch-up saccade.
    assert!(err < 1.5, "{err}");
    // 45 deg/s is beyond pursuit: the eye moves at its 30 deg/s and catch-up saccades make up the rest.
    let (v, err, catch_ups) = pursuit_run(45.0);
    println!("pursuit at 45 deg/s: median eye velocity {v:.2} deg/s, error up to {err:.2} deg, {catch_ups} catch-ups");
    assert!((v - 30.0).abs() < 1.5, "{v}");
    assert!(catch_ups >= 3, "{catch_ups}");
    // A catch-up every ~0.1 s latency of 1.5 degrees' error: the error stays below a few degrees.
    assert!(err < 4.0, "{err}");
}

fn lid_run(to_deg: f32) -> (f64, f64, f64, f32, f32) {
    let mut d = GazeDriver::new(quiet_config(), 3);
    d.set_record_events(true);
    let cyc = d.config().geometry.cyclopean_mm();
    d.look_at(cyc + 600.0 * Vec3::Z);
    let dt = 0.0005f64;
    for _ in 0..2000 {
        d.advance(dt as f32);
    }
    d.take_events();
    d.look_at(cyc + 600.0 * crate::fick::gaze_direction(0.0, to_deg.to_radians()));
    let t_begin = d.time_s();
    let (mut eye, mut lid, mut start) = (Vec::new(), Vec::new(), None);
    for _ in 0..4000 {
        d.advance(dt as f32);
        eye.push(d.frame().fick_radians[0].y.to_degrees());
        lid.push(d.frame().lid_vertical_radians[0].to_degrees());
        for e in d.take_events() {
            if let DriverEvent::Saccade(s) = e {
                start.get_or_insert(s);
            }
        }
    }
    let s = start.unwrap();
    // Onset: 0.002 degrees off the start. Before its own saccade the lid moves with the eye by less: it
    // follows the cyclopean elevation, which differs from this eye's by under 0.1 % of the eye's motion.
    let i0 = (eye.iter().position(|v| (v - eye[0]).abs() > 0.002).unwrap()) as f64 * dt;
    let l0 = (lid.iter().position(|v| (v - lid[0]).abs() > 0.002).unwrap()) as f64 * dt;
    let peak =
        |x: &[f32]| (1..x.len()).max_by(|&a, &b| (x[a] - x[a - 1]).abs().total_cmp(&(x[b] - x[b - 1]).abs())).unwrap();
    let (pe, pl) = (peak(&eye) as f64 * dt, peak(&lid) as f64 * dt);
    let at_end = (((s.start_s + s.duration_s as f64 - t_begin) / dt) as usize).min(eye.len() - 1);
    let lid_share = (lid[at_end] - lid[0]) / (eye[at_end] - eye[0]);
    (l0 - i0, pl - pe, s.duration_s as f64, lid_share, (lid[lid.len() - 1] - eye[eye.len() - 1]).abs())
}

#[test]
fn lid_saccades_follow_vertical_eye_saccades() {
    // FACTS (Becker and Fuchs 1988): lid saccades start about 5 ms after the eye's and peak at about the same
    // time; downward ones match the eye; upward ones are smaller and slower; the lid then drifts to 1:1.
    let (delay, peak_lag, _, share, final_gap) = lid_run(-20.0);
    println!(
        "down 20: lid starts {:.1} ms late, peaks {:.1} ms after the eye, covers {share:.2}",
        delay * 1e3,
        peak_lag * 1e3
    );
    // Sampled at 0.5 ms: one sample either way.
    assert!((delay - 0.005).abs() <= 0.001, "{delay}");
    assert!(peak_lag.abs() <= 0.001, "{peak_lag}");
    assert!((share - 1.0).abs() < 0.02, "{share}");
    assert!(final_gap < 0.05, "{final_gap}");
    let (delay, peak_lag, _, share, final_gap) = lid_run(20.0);
    println!(
        "up 20: lid starts {:.1} ms late, peaks {:.1} ms after the eye, covers {share:.2}",
        delay * 1e3,
        peak_lag * 1e3
    );
    // The slower upward profile leaves its start more gently: it passes the 0.002-degree onset threshold
    // up to 2.5 ms after it starts.
    assert!((0.005 - 0.001..=0.005 + 0.0025).contains(&delay), "{delay}");
    assert!(share < 0.9, "upward lid saccades fall short: {share}");
    assert!(peak_lag > 0.0, "and are slower: {peak_lag}");
    // Two seconds later (eight drift time constants) the lid is back on 1:1.
    assert!(final_gap < 0.05, "{final_gap}");
}

#[test]
fn saccade_latency_to_new_targets_matches_the_literature() {
    let mut d = GazeDriver::new(quiet_config(), 8);
    d.set_record_events(true);
    let cyc = d.config().geometry.cyclopean_mm();
    let mut latencies = Vec::new();
    for k in 0..300 {
        let h = if k % 2 == 0 { 10.0f32 } else { -10.0 };
        d.look_at(cyc + 600.0 * crate::fick::gaze_direction(h.to_radians(), 0.0));
        let t0 = d.time_s();
        let mut first = None;
        for _ in 0..1000 {
            d.advance(0.001);
            for e in d.take_events() {
                if let DriverEvent::Saccade(s) = e {
                    first.get_or_insert(s.start_s - t0);
                }
            }
        }
        latencies.push(first.unwrap());
    }
    let mean = latencies.iter().sum::<f64>() / latencies.len() as f64;
    println!("latency: mean {:.0} ms", mean * 1e3);
    // FACTS: 180 to 200 ms, range 100 to 300 (stepped at 1 ms).
    assert!(latencies.iter().all(|l| (0.1..=0.302).contains(l)));
    assert!((0.175..=0.205).contains(&mean), "{mean}");
}

#[test]
fn same_seed_gives_the_same_gaze() {
    let model = crate::synthetic::model(8, 2, 5, 1);
    let run = |seed| {
        let mut d = GazeDriver::new(DriverConfig::default(), seed);
        let mut g = crate::Gaze::ZERO;
        (0..3000)
            .map(|_| {
                d.step(1.0 / 60.0, &model.aperture, &mut g);
                assert!(g.is_finite());
                g
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn vergence_and_listing_in_driver_frames() {
    let mut d = GazeDriver::new(quiet_config(), 1);
    let g = d.config().geometry;
    let target = Vec3::new(100.0, 80.0, 300.0);
    d.look_at(target);
    for _ in 0..2000 {
        d.advance(0.001);
    }
    let f = *d.frame();
    for eye in Eye::BOTH {
        let want = g.fick_to_target(eye, target);
        assert!(f.fick_radians[eye.idx()].abs_diff_eq(want, 1e-3), "{eye:?}");
    }
    assert!(fixation_error_deg(&f, &g, target) < 0.05);
}

// Real recordings.

#[test]
fn lund_tracker_recordings_import_at_500_hz() {
    for (file, lost, blinks) in [
        ("gaze/lund2013/UH21_img_Rome_labelled_RA.csv", 0, 0),
        ("gaze/lund2013/TL20_img_konijntjes_labelled_RA.csv", 23, 1),
    ] {
        let text = data(file);
        let rec = parse_tracker(&text, &TrackerOptions::default()).unwrap();
        assert_eq!(rec.samples.len(), 4988);
        assert!((rec.sample_rate_hz() - 500.0).abs() < 5.0, "{}", rec.sample_rate_hz());
        assert!((rec.duration_s() - 9.976).abs() < 0.01);
        let geometry = rec.geometry.expect("read from the comment line");
        assert_eq!(geometry.size_px, Vec2::new(1024.0, 768.0));
        assert!((geometry.distance_mm - 670.0).abs() < 1e-3);
        assert_eq!(rec.blinks.len(), blinks, "{file}");
        // The lost (0, 0) samples lie inside the blink: 23 lost + the other blink-labelled samples.
        let not_valid = rec.samples.len() - rec.count(SampleStatus::Valid);
        assert!(not_valid >= lost);
        // Fick horizontal of the cyclopean target is the file's x_deg with the sign flipped (screen right is
        // the subject's right, -X), to the file's 4 decimals.
        let cyc = rec.eyes.cyclopean_mm();
        let mut checked = 0;
        for (line, s) in text.lines().filter(|l| !l.starts_with('#')).skip(1).zip(&rec.samples) {
            let f: Vec<&str> = line.split(',').collect();
            if s.status != SampleStatus::Valid {
                continue;
            }
            let x_deg: f32 = f[6].parse().unwrap();
            let (h, _) = crate::fick::try_direction_to_fick(s.target_mm - cyc).unwrap();
            assert!((h.to_degrees() + x_deg).abs() < 2e-3, "{line}");
            checked += 1;
        }
        assert!(checked > 4500);
        // Playing it back gives finite gaze and closes the eyes in the labelled blink.
        let model = crate::synthetic::model(8, 2, 5, 1);
        let mut player = rec.player();
        for i in 0..600 {
            assert!(player.gaze_at(i as f64 / 60.0, &model.aperture).is_finite());
        }
        for [start, end] in &rec.blinks {
            println!("{file}: blink {start:.3} to {end:.3} s");
            let mid = player.frame_at(start + 0.45 * (end - start));
            assert!(mid.closing[0] < 0.05, "{}", mid.closing[0]);
        }
    }
}

#[test]
fn lund_labelled_saccades_follow_a_main_sequence_like_facts() {
    // A check of FACTS' duration line on real data: runs of label 2 (saccade) in both files, duration from
    // the coder's boundaries, amplitude from the positions before and after.
    let mut amps = Vec::new();
    let mut durs = Vec::new();
    for file in ["gaze/lund2013/UH21_img_Rome_labelled_RA.csv", "gaze/lund2013/TL20_img_konijntjes_labelled_RA.csv"] {
        let text = data(file);
        let rows: Vec<Vec<f64>> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .skip(1)
            .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
            .collect();
        let mut i = 1;
        while i < rows.len() {
            if rows[i][8] == 2.0 {
                let j = (i..rows.len()).find(|&j| rows[j][8] != 2.0).unwrap_or(rows.len() - 1);
                let a = Vec2::new((rows[j][6] - rows[i - 1][6]) as f32, (rows[j][7] - rows[i - 1][7]) as f32);
                amps.push(a.length() as f64);
                durs.push((rows[j][1] - rows[i - 1][1]) * 1e-3);
                i = j;
            } else {
                i += 1;
            }
        }
    }
    let (intercept_s, slope_s) = fit_line(&amps, &durs);
    println!(
        "Lund 2013 labelled saccades: {} saccades, D = {:.1} ms + {:.2} ms/deg A",
        amps.len(),
        intercept_s * 1e3,
        slope_s * 1e3
    );
    // 59 saccades of 0.5 to 24 degrees, boundaries by hand at 2 ms: the fit is loose. It lands near FACTS'
    // line (2 to 2.7 ms/deg, 20 to 30 ms): within 1.5x of the slope and 10 ms of the intercept.
    assert!((0.0015..=0.0040).contains(&slope_s), "{slope_s}");
    assert!((0.010..=0.040).contains(&intercept_s), "{intercept_s}");
}

#[test]
fn live_link_face_capture_imports() {
    let text = data("capture/livelink-jmtechart/MySlate_3_Jason_Millers_iPhone.csv");
    let rec = parse_live_link_csv(&text, &LiveLinkOptions::default()).unwrap();
    assert_eq!(rec.frames.len(), 328);
    assert_eq!(rec.count_column, "BlendShapeCount");
    // FACTS: 60 fps; 328 frames are about 5.5 s.
    assert!((rec.duration_s() - 327.0 / 60.0).abs() < 0.05, "{}", rec.duration_s());
    // One blink: the closing factor goes to 0 and back, both eyes.
    let closed: Vec<usize> = (0..rec.frames.len()).filter(|&i| rec.frames[i].closing[0] < 0.2).collect();
    assert!(!closed.is_empty() && closed.windows(2).all(|w| w[1] == w[0] + 1), "{closed:?}");
    assert!(rec.frames[0].closing[0] > 0.9 && rec.frames[0].closing[1] > 0.9);
    // Per eye, the horizontal angle must move with that eye's own look-out minus look-in blend shapes
    // (+X out for the left eye, -X out for the right): the check that the crossed rotation columns are right.
    let lines: Vec<&str> = text.lines().collect();
    let names: Vec<&str> = lines[0].split(',').collect();
    let col = |n: &str| names.iter().position(|x| *x == n).unwrap();
    let value = |row: &str, n: &str| row.split(',').nth(col(n)).unwrap().parse::<f64>().unwrap();
    for (eye, side, sign) in [(Eye::Left, "Left", 1.0), (Eye::Right, "Right", -1.0)] {
        let h: Vec<f64> = rec.frames.iter().map(|f| f.fick_radians[eye.idx()].x as f64).collect();
        let out: Vec<f64> = lines[1..]
            .iter()
            .map(|r| sign * (value(r, &format!("EyeLookOut{side}")) - value(r, &format!("EyeLookIn{side}"))))
            .collect();
        let (_, b) = fit_line(&out, &h);
        assert!(b > 0.0, "{eye:?}: {b}");
        // Both eyes look in (a phone held close): the left eye turns to -X, the right to +X.
        assert!(h[0] * sign < 0.0, "{eye:?}");
    }
    // ARKit roll is sin(yaw) tan(pitch), the false torsion of its Euler order and no torsion about the line of
    // sight, which is why torsion comes from Listing's law (the file has 10 digits; 1e-5 is float noise).
    for r in &lines[1..] {
        for e in ["LeftEye", "RightEye"] {
            let (y, p) = (value(r, &format!("{e}Yaw")), value(r, &format!("{e}Pitch")));
            assert!((value(r, &format!("{e}Roll")) - y.sin() * p.tan()).abs() < 1e-5, "{r}");
        }
    }
    // The other spelling of the count column.
    let other = text.replacen("BlendShapeCount", "BlendshapeCount", 1);
    let rec2 = parse_live_link_csv(&other, &LiveLinkOptions::default()).unwrap();
    assert_eq!(rec2.count_column, "BlendshapeCount");
    assert_eq!(rec2.frames, rec.frames);
    let model = crate::synthetic::model(8, 2, 5, 1);
    let mut player = rec.player();
    for i in 0..400 {
        assert!(player.gaze_at(i as f64 / 60.0, &model.aperture).is_finite());
    }
}

#[test]
fn cutscene_sample_parses_and_plays() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../static/samples/cutscene.json");
    let text = std::fs::read_to_string(path).unwrap();
    let clip = parse_keyframes(&text).unwrap();
    assert!(clip.duration_s > 1.0);
    assert!(clip.value_at(Channel::Closing(None), 0.0).is_some());
    let model = crate::synthetic::model(8, 2, 5, 1);
    let mut player = super::KeyframePlayer::new(clip.clone()).with_blinks(BlinkModel::new(BlinkConfig::default(), 1));
    for i in 0..(clip.duration_s * 60.0) as usize {
        assert!(player.gaze_at(i as f64 / 60.0, &model.aperture).is_finite());
    }
}

// Malformed files: one helper, one case per class.

fn check_error<T: std::fmt::Debug>(
    result: Result<T, ImportError>,
    kind: ImportErrorKind,
    line: usize,
    column: usize,
    says: &str,
) {
    let e = result.expect_err("should be rejected");
    let text = e.to_string();
    assert_eq!((e.kind(), e.line(), e.column()), (kind, line, column), "{text}");
    assert!(text.starts_with(&format!("line {line}, column {column}: ")), "{text}");
    assert!(text.contains(says), "{text}");
}

#[test]
fn malformed_keyframes_are_rejected_with_line_and_column() {
    let doc = |channels: &str| {
        format!(
            "{{\n  \"format\": \"gazeskin-keyframes\",\n  \"version\": 1,\n  \"channels\": {{\n{channels}\n  }}\n}}"
        )
    };
    use ImportErrorKind::*;
    let k = parse_keyframes;
    check_error(k(&doc("    \"closing\": [{\"t_s\": 0 \"value\": 1}]")), Syntax, 5, 27, "expected `,`");
    check_error(
        k(&doc("    \"closing\": [{\"t_s\": 0, \"value\": 1}],\n    \"eyes.yaw\": []")),
        UnknownName,
        6,
        14,
        "unknown channel \"eyes.yaw\"; use one of",
    );
    check_error(
        k(&doc("    \"closing\": [\n      {\"t_s\": 1, \"value\": 1},\n      {\"t_s\": 0.5, \"value\": 0}\n    ]")),
        NotIncreasing,
        7,
        30,
        "sort the keys by t_s",
    );
    check_error(
        k(&doc("    \"closing\": [{\"t_s\": 0, \"value\": 1, \"interp\": \"bezier\"}]")),
        UnknownName,
        5,
        57,
        "unknown variant `bezier`",
    );
    check_error(k(&doc("    \"closing\": [{\"t_s\": 0, \"value\": \"open\"}]")), NotANumber, 5, 42, "invalid type");
    check_error(k(&doc("    \"closing\": []")), Empty, 5, 17, "needs at least one key");
    check_error(
        k(&doc("    \"closing\": [{\"t_s\": 0, \"value\": 1}],\n    \"closing\": [{\"t_s\": 0, \"value\": 1}]")),
        Duplicate,
        6,
        13,
        "appears twice",
    );
    check_error(k("{\"format\": \"keys\", \"version\": 1, \"channels\": {}}"), Unsupported, 1, 17, "set \"format\"");
    check_error(
        k("{\"format\": \"gazeskin-keyframes\", \"version\": 2, \"channels\": {}}"),
        Unsupported,
        1,
        45,
        "write \"version\": 1",
    );
    check_error(
        k("{\"format\": \"gazeskin-keyframes\", \"version\": 1}"),
        MissingColumn,
        1,
        46,
        "missing field `channels`",
    );
    check_error(
        k("{\"format\": \"gazeskin-keyframes\", \"version\": 1, \"speed\": 2, \"channels\": {}}"),
        UnknownName,
        1,
        54,
        "unknown field `speed`",
    );
    check_error(
        k("{\"format\": \"gazeskin-keyframes\", \"version\": 1, \"duration_s\": -1, \"channels\": {}}"),
        OutOfRange,
        1,
        48,
        "positive number",
    );
}

const LUND_HEAD: &str = "# screen 1024x768 px, 0.38x0.30 m, viewing distance 0.67 m\nt_ms,x_px,y_px,label\n";

#[test]
fn malformed_tracker_files_are_rejected_with_line_and_column() {
    use ImportErrorKind::*;
    let o = TrackerOptions::default();
    let p = |s: &str| parse_tracker(s, &o);
    check_error(p("# only a comment\n"), Empty, 1, 1, "no header line");
    check_error(p("x_px,y_px\n1,2\n"), MissingColumn, 1, 1, "no time column");
    check_error(p("t_ms,x_px,y_px\n0,1,2\n"), MissingColumn, 1, 1, "needs the screen geometry");
    check_error(p("t_ms,a,b\n0,1,2\n"), MissingColumn, 1, 1, "no gaze columns x_deg and y_deg");
    check_error(
        p(&format!("{LUND_HEAD}0,512,384,1\n2,512,1\n4,512,384,1\n")),
        FieldCount,
        4,
        8,
        "3 fields where the header has 4",
    );
    check_error(
        p(&format!("{LUND_HEAD}0,512,384,1\n2,51x2,384,1\n")),
        NotANumber,
        4,
        3,
        "x_px is \"51x2\", not a number",
    );
    check_error(
        p(&format!("{LUND_HEAD}0,512,384,1\n2,512,384,1\n2,512,384,1\n")),
        NotIncreasing,
        5,
        1,
        "sort the samples by time",
    );
    check_error(p(&format!("{LUND_HEAD}0,512,384,1\n2,512,384,fix\n")), NotANumber, 4, 11, "label is \"fix\"");
    check_error(p(&format!("{LUND_HEAD}inf,512,384,1\n")), OutOfRange, 3, 1, "write a finite number");
    check_error(p(&format!("{LUND_HEAD}0,0,0,1\n2,0,0,1\n")), Empty, 4, 1, "no valid gaze sample");
    // TSV with degrees, a lost sample and a long gap: accepted, the short gap interpolated, the long one held.
    let tsv = "t_s\tx_deg\ty_deg\n0\t0\t0\n0.002\tnan\tnan\n0.004\t2\t0\n0.006\t\t\n0.5\t4\t0\n";
    let rec = parse_tracker(tsv, &o).unwrap();
    let st: Vec<SampleStatus> = rec.samples.iter().map(|s| s.status).collect();
    assert_eq!(st[1], SampleStatus::Interpolated);
    assert_eq!(st[3], SampleStatus::Held);
    assert!((rec.samples[1].target_mm - 0.5 * (rec.samples[0].target_mm + rec.samples[2].target_mm)).length() < 1e-3);
    assert_eq!(rec.samples[3].target_mm, rec.samples[2].target_mm);
}

#[test]
fn malformed_live_link_files_are_rejected_with_line_and_column() {
    use ImportErrorKind::*;
    let head = "Timecode,BlendShapeCount,EyeBlinkLeft,EyeBlinkRight,LeftEyeYaw,LeftEyePitch,RightEyeYaw,RightEyePitch";
    let row = "00:00:01:02.500,2,0.1,0.1,0.01,0.02,0.01,0.02";
    let o = LiveLinkOptions::default();
    let p = |body: &str| parse_live_link_csv(&format!("{head}\n{body}\n"), &o);
    check_error(parse_live_link_csv("", &o), Empty, 1, 1, "no header line");
    check_error(parse_live_link_csv("Time,EyeBlinkLeft\n", &o), MissingColumn, 1, 1, "not Timecode");
    check_error(parse_live_link_csv("Timecode,EyeBlinkLeft\n", &o), MissingColumn, 1, 10, "no BlendShapeCount");
    check_error(
        parse_live_link_csv("Timecode,BlendShapeCount,EyeBlinkLeft\n", &o),
        MissingColumn,
        1,
        38,
        "no EyeBlinkRight",
    );
    check_error(
        parse_live_link_csv(&format!("{head},EyeBlinkLeft\n"), &o),
        Duplicate,
        1,
        head.len() + 2,
        "column EyeBlinkLeft appears twice",
    );
    check_error(p(&row.replace("00:00:01:02.500", "00:00:01")), NotANumber, 2, 1, "HH:MM:SS:FF.fff");
    let at_60 = LiveLinkOptions { fps: Some(60.0), ..LiveLinkOptions::default() };
    check_error(
        parse_live_link_csv(&format!("{head}\n{}\n", row.replace("02.500", "61.000")), &at_60),
        OutOfRange,
        2,
        1,
        "has frame 61 at 60 frames per second",
    );
    check_error(p(&row.replace("00:00:01", "24:00:01")), OutOfRange, 2, 1, "hours below 24");
    let swapped = LiveLinkOptions { blink_open_at: 0.8, blink_closed_at: 0.1, ..LiveLinkOptions::default() };
    check_error(
        parse_live_link_csv(&format!("{head}\n{row}\n"), &swapped),
        OutOfRange,
        1,
        1,
        "--blink-open-at and --blink-closed-at",
    );
    check_error(p(&format!("{row}\n{row}")), NotIncreasing, 3, 1, "recording order");
    check_error(p(&row.replacen(",2,", ",two,", 1)), NotANumber, 2, 17, "BlendShapeCount is \"two\"");
    check_error(p(&row.replacen("0.1,0.1", "0.1,1.7", 1)), OutOfRange, 2, 23, "EyeBlinkRight is 1.7");
    check_error(p(&row.replacen("0.01,0.02", "4.0,0.02", 1)), OutOfRange, 2, 27, "LeftEyeYaw is 4.0");
    check_error(p(&row.replacen("0.1,0.1", "0.1,abc", 1)), NotANumber, 2, 23, "EyeBlinkRight is \"abc\"");
    check_error(p(&format!("{row},5")), FieldCount, 2, 47, "9 fields where the header has 8");
}

#[test]
fn keyframe_format_example_in_the_docs_parses() {
    // The JSON block in `keyframes.rs`'s module documentation, so the documented format stays true.
    let source = include_str!("keyframes.rs");
    let json: String = source
        .lines()
        .skip_while(|l| *l != "//! ```json")
        .skip(1)
        .take_while(|l| *l != "//! ```")
        .map(|l| l.strip_prefix("//! ").unwrap_or(l.strip_prefix("//!").unwrap_or(l)))
        .collect::<Vec<_>>()
        .join("\n");
    let clip = parse_keyframes(&json).unwrap();
    assert_eq!(clip.channels.len(), 4);
    assert_eq!(clip.duration_s, 4.0);
    let f = clip.frame_at(1.0);
    assert!((f.fick_radians[1].x.to_degrees() - 20.0).abs() < 1e-4);
    assert!(f.head_rotation.is_normalized());
}

/// The Live Link sample rewritten as a 30 fps take: every other frame, its frame number halved (the
/// fraction kept), as Live Link Face writes a take whose timecode runs at 30 fps.
fn live_link_at_30_fps(text: &str) -> String {
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for row in lines.step_by(2) {
        let (timecode, rest) = row.split_once(',').unwrap();
        let (hms, frame) = timecode.rsplit_once(':').unwrap();
        let (whole, fraction) = frame.split_once('.').unwrap();
        let half = whole.parse::<u32>().unwrap() / 2;
        out.push_str(&format!("{hms}:{half:02}.{fraction},{rest}\n"));
    }
    out
}

#[test]
fn live_link_frame_rate_is_detected_from_the_timecodes() {
    let text = data("capture/livelink-jmtechart/MySlate_3_Jason_Millers_iPhone.csv");
    let rec = parse_live_link_csv(&text, &LiveLinkOptions::default()).unwrap();
    assert_eq!(rec.fps, 60.0);
    assert!(rec.warnings.is_empty(), "{:?}", rec.warnings);
    // Regression: a 30 fps take was read at 60 fps, silently, and played at double speed in half the time.
    let slow = live_link_at_30_fps(&text);
    let rec30 = parse_live_link_csv(&slow, &LiveLinkOptions::default()).unwrap();
    assert_eq!((rec30.fps, rec30.frames.len()), (30.0, 164));
    // As long as the 60 fps take, to within a frame at 30 fps (the sub-frame fractions were kept as written).
    assert!((rec30.duration_s() - rec.duration_s()).abs() < 1.0 / 30.0, "{}", rec30.duration_s());
    // The option overrides the detection.
    let forced = LiveLinkOptions { fps: Some(60.0), ..LiveLinkOptions::default() };
    let rec_forced = parse_live_link_csv(&slow, &forced).unwrap();
    let step = |r: &super::FaceRecording| r.frames[2].t_s - r.frames[1].t_s;
    assert_eq!(rec_forced.fps, 60.0);
    // 1e-3 s: the kept sub-frame fractions move a step by up to a millisecond.
    assert!((step(&rec30) - 1.0 / 30.0).abs() < 1e-3 && (step(&rec_forced) - 1.0 / 60.0).abs() < 1e-3);
    check_error(
        parse_live_link_csv(&text, &LiveLinkOptions { fps: Some(0.0), ..LiveLinkOptions::default() }),
        ImportErrorKind::OutOfRange,
        1,
        1,
        "not a positive number",
    );
    // A take shorter than a second cannot tell: 60 assumed, with a warning.
    let short: String = text.lines().take(20).map(|l| format!("{l}\n")).collect();
    let rec_short = parse_live_link_csv(&short, &LiveLinkOptions::default()).unwrap();
    assert_eq!(rec_short.fps, 60.0);
    assert!(rec_short.warnings[0].message.contains("--timecode-fps"), "{:?}", rec_short.warnings);
}

#[test]
fn live_link_takes_with_a_bom_past_midnight_or_cut_off_import() {
    let text = data("capture/livelink-jmtechart/MySlate_3_Jason_Millers_iPhone.csv");
    let o = LiveLinkOptions::default();
    let rec = parse_live_link_csv(&text, &o).unwrap();
    // A UTF-8 byte-order mark before the header (Excel writes one).
    let bom = parse_live_link_csv(&format!("\u{feff}{text}"), &o).unwrap();
    assert_eq!(bom.frames, rec.frames);
    // The take's timecodes moved to just before midnight (its first frame at 23:59:58): frames after
    // 00:00:00 follow on, the times are those of the original.
    let rows: Vec<&str> = text.lines().collect();
    let mut moved = format!("{}\n", rows[0]);
    for row in &rows[1..] {
        let (timecode, rest) = row.split_once(',').unwrap();
        let parts: Vec<&str> = timecode.split(':').collect();
        let second: u32 = parts[1].parse::<u32>().unwrap() * 60 + parts[2].parse::<u32>().unwrap();
        let s = (second + 86_398 - (32 * 60 + 9)) % 86_400;
        moved.push_str(&format!("{:02}:{:02}:{:02}:{},{rest}\n", s / 3600, s / 60 % 60, s % 60, parts[3]));
    }
    assert!(moved.contains("\n00:00:00:"), "the moved take must cross midnight");
    let night = parse_live_link_csv(&moved, &o).unwrap();
    assert_eq!(night.frames.len(), rec.frames.len());
    for (a, b) in night.frames.iter().zip(&rec.frames) {
        // 1e-9 s: the same differences of seconds of the day, a day apart.
        assert!((a.t_s - b.t_s).abs() < 1e-9, "{} against {}", a.t_s, b.t_s);
    }
    // A last line cut off mid-way (the recorder stopped while writing): dropped with a warning.
    let cut = format!("{text}{}", &rows[5][..40]);
    let rec_cut = parse_live_link_csv(&cut, &o).unwrap();
    assert_eq!(rec_cut.frames, rec.frames);
    assert_eq!(rec_cut.warnings.len(), 1, "{:?}", rec_cut.warnings);
    assert_eq!(rec_cut.warnings[0].line, rows.len() + 1);
    assert!(rec_cut.warnings[0].to_string().contains("cut off"), "{}", rec_cut.warnings[0]);
    // The same short line in the middle still refuses the file.
    let middle = format!("{}\n{}\n{}", rows[0], &rows[5][..40], rows[1..].join("\n"));
    check_error(parse_live_link_csv(&middle, &o), ImportErrorKind::FieldCount, 2, 41, "fields where the header");
}

/// Pearson correlation of two series.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (ma, mb) = (mean(a), mean(b));
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let var = |x: &[f64], m: f64| x.iter().map(|v| (v - m).powi(2)).sum::<f64>();
    cov / (var(a, ma) * var(b, mb)).sqrt()
}

#[test]
fn live_link_rotation_columns_are_the_other_eye_by_vergence() {
    // Both eyes turning out (the look-out minus look-in shapes of both) must spread the character's eyes:
    // the left (+X) eye's horizontal angle up, the right's down. The eyes move together most of the time,
    // so only this difference tells which column is which eye.
    let text = data("capture/livelink-jmtechart/MySlate_3_Jason_Millers_iPhone.csv");
    let lines: Vec<&str> = text.lines().collect();
    let names: Vec<&str> = lines[0].split(',').collect();
    let value = |row: &str, n: &str| {
        row.split(',').nth(names.iter().position(|x| *x == n).unwrap()).unwrap().parse::<f64>().unwrap()
    };
    let out = |r: &str, side: &str| value(r, &format!("EyeLookOut{side}")) - value(r, &format!("EyeLookIn{side}"));
    let divergence: Vec<f64> = lines[1..].iter().map(|r| out(r, "Left") + out(r, "Right")).collect();
    let spread = |columns: super::arkit::EyeColumns| -> f64 {
        let o = LiveLinkOptions { eye_columns: columns, ..LiveLinkOptions::default() };
        let rec = parse_live_link_csv(&text, &o).unwrap();
        let h: Vec<f64> = rec.frames.iter().map(|f| (f.fick_radians[0].x - f.fick_radians[1].x) as f64).collect();
        correlation(&h, &divergence)
    };
    let (crossed, as_named) = (spread(super::arkit::EyeColumns::Crossed), spread(super::arkit::EyeColumns::AsNamed));
    println!("eyes' spread against both looking out: crossed {crossed:.3}, as named {as_named:.3}");
    // 0.9: the sample gives 0.98; a wrong mapping gives the same magnitude with the other sign.
    assert!(crossed > 0.9 && as_named < -0.9, "crossed {crossed}, as named {as_named}");
}

#[test]
fn a_one_frame_blink_survives_a_30_fps_render() {
    // 60 fps, eyes open but for one closed frame at 0.5 s (17 ms: ARKit's shortest blinks).
    let head = "Timecode,BlendShapeCount,EyeBlinkLeft,EyeBlinkRight,LeftEyeYaw,LeftEyePitch,RightEyeYaw,RightEyePitch";
    let mut text = format!("{head}\n");
    for k in 0..60 {
        let blink = if k == 30 { 0.9 } else { 0.05 };
        text.push_str(&format!("00:00:01:{k:02}.000,2,{blink},{blink},0,0,0,0\n"));
    }
    let rec = parse_live_link_csv(&text, &LiveLinkOptions::default()).unwrap();
    // A 30 fps render whose frames fall 8 ms either side of the closed frame (0.492 s, 0.525 s).
    let times: Vec<f64> = (0..30).map(|k| 0.0253 + k as f64 / 30.0).collect();
    let least = |f: &dyn Fn(f64) -> f32| times.iter().map(|&t| f(t)).fold(1.0f32, f32::min);
    // Sampled at instants, the render never gets below half closed: the blink is lost.
    let instants = least(&|t| rec.frame_at(t).closing[0]);
    assert!(instants > 0.4, "{instants}");
    // Over each output frame's 33 ms, the closed frame shows (c = 0 at EyeBlink 0.9, above closed_at).
    let mut player = rec.player();
    player.set_output_frame_s(1.0 / 30.0);
    let over = least(&|t| player.clone().frame_at(t).closing[0]);
    assert_eq!(over, 0.0);
    // Open stretches stay open.
    assert_eq!(player.frame_at(0.1).closing, [1.0, 1.0]);
}

#[test]
fn tracker_drops_a_junk_last_sample_with_a_warning() {
    let o = TrackerOptions::default();
    let good = format!("{LUND_HEAD}0,512,384,1\n2,520,384,1\n");
    let rec = parse_tracker(&good, &o).unwrap();
    // A final junk row with time 0, then a line cut off without a line break: both dropped.
    for (junk, says) in [("0,0,0,0\n", "not after the previous"), ("4,51", "fields where the header")] {
        let r = parse_tracker(&format!("{good}{junk}"), &o).unwrap();
        assert_eq!(r.samples, rec.samples);
        assert_eq!(r.warnings.len(), 1);
        assert_eq!(r.warnings[0].line, 5);
        assert!(r.warnings[0].message.contains(says), "{}", r.warnings[0]);
    }
    // Time 0 anywhere but last is still an error.
    check_error(
        parse_tracker(&format!("{good}0,0,0,0\n6,520,384,1\n"), &o),
        ImportErrorKind::NotIncreasing,
        5,
        1,
        "sort the samples by time",
    );
}

#[test]
fn error_messages_quote_at_most_a_few_hundred_characters() {
    // Regression: a 50 MB one-line file gave a 52 MB error message. 8 MB here: the bound is the same.
    let huge = "x".repeat(8 << 20);
    let checks = [
        parse_live_link_csv(&huge, &LiveLinkOptions::default()).unwrap_err(),
        parse_live_link_csv(&format!("Timecode,{huge},BlendShapeCount,{huge}\n"), &LiveLinkOptions::default())
            .unwrap_err(),
        parse_tracker(&format!("t_ms,x_deg,y_deg\n0,{huge},1\n"), &TrackerOptions::default()).unwrap_err(),
        parse_tracker(&format!("t_ms,x_deg,y_deg\n0,1,1\n{huge},1,1\n2,1,1\n"), &TrackerOptions::default())
            .unwrap_err(),
    ];
    for e in checks {
        let text = e.to_string();
        // 200 characters of excerpt, its "... (N more characters)" and the message around it.
        assert!(text.len() < 600, "{} bytes: {}", text.len(), &text[..600]);
        assert!(text.contains("more characters"), "{text}");
    }
}
