//! The replay's three plots, drawn with `plotters` into an RGB buffer and encoded as PNG with
//! `image` (so no system font or image library is involved; the text font is DejaVu Sans, embedded
//! by the `dejavu` crate and registered with plotters' `ab_glyph` renderer once per process).
//!
//! - `trajectory.png` (paper Fig. 5/7): top-down view, equal aspect, east to the right and north up
//!   (the set's world frame is NED: x north, y east). Left the raw predictions, right the EKF
//!   (`calibrated` if it ran, else the last EKF configuration), each coloured by its translation
//!   error on one green → yellow → red scale shown by the colour bar (clipped at the raw errors'
//!   95th percentile), over the ground truth in grey; 1σ ellipses (x/y, axis-aligned: the variances
//!   are per axis) every `k` poses, `k` chosen for about 40 ellipses.
//! - `errors.png` (paper Fig. 4): per axis `Tx, Ty, Tz, R` the signed error over time with the ±σ band,
//!   left with the learned variances, right with the calibrated ones, the 1σ coverage in each title.
//! - `cdf.png`: the cumulative distribution of translation and rotation errors per configuration.

use super::calibration::AXES;
use super::{ConfigResult, Configuration, ReplayError, ReplayResult};
use crate::io::dataset::Dataset;
use crate::trajectory::{StampedPose, nearest};
use coordinet_core::metrics::{rotation_error_deg, translation_error};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult<T> = Result<T, Box<dyn std::error::Error + Send + Sync>>;
/// A plot's drawing function.
/// Every chart here: f64 by f64 on a bitmap.
type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type Draw<'r> = &'r dyn Fn(&Area<'_>) -> DrawResult<()>;

const FONT: &str = "sans-serif";
const GREY: RGBColor = RGBColor(150, 150, 150);
const ELLIPSE: RGBColor = RGBColor(40, 90, 200);
const CONFIG_COLOURS: [RGBColor; 4] =
    [RGBColor(120, 120, 120), RGBColor(230, 140, 20), RGBColor(40, 90, 200), RGBColor(20, 160, 60)];

/// Renders the three plots: `(file name, PNG bytes)`.
pub fn render_all(result: &ReplayResult, dataset: &Dataset) -> Result<Vec<(&'static str, Vec<u8>)>, ReplayError> {
    let plots: [(&'static str, (u32, u32), Draw<'_>); 3] = [
        ("trajectory.png", (1600, 820), &|a| trajectory(a, result, dataset)),
        ("errors.png", (1500, 1200), &|a| errors(a, result, dataset)),
        ("cdf.png", (1400, 600), &|a| cdf(a, result, dataset)),
    ];
    plots.into_iter().map(|(name, size, draw)| Ok((name, render(name, size, draw)?))).collect()
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded font always parses; a failure would only leave text undrawn.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Draws into a white `size` buffer with `draw` and encodes it as PNG.
fn render(name: &str, size: (u32, u32), draw: Draw<'_>) -> Result<Vec<u8>, ReplayError> {
    register_font();
    let fail = |e: &dyn std::fmt::Display| ReplayError::Plot { name: name.into(), message: e.to_string() };
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw(&root).map_err(|e| fail(&e))?;
        root.present().map_err(|e| fail(&e))?;
    }
    let mut png = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new(&mut png);
    image::ImageEncoder::write_image(encoder, &buf, size.0, size.1, image::ExtendedColorType::Rgb8)
        .map_err(|e| fail(&e))?;
    Ok(png)
}

/// The green → yellow → red map of `v` in `[0, 1]` (clamped).
pub fn error_colour(v: f64) -> RGBColor {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 1.0 };
    let lerp = |a: u8, b: u8, s: f64| (f64::from(a) + (f64::from(b) - f64::from(a)) * s).round() as u8;
    let (a, b, s) =
        if v < 0.5 { ((30, 170, 60), (250, 210, 0), v * 2.0) } else { ((250, 210, 0), (215, 25, 30), v * 2.0 - 1.0) };
    RGBColor(lerp(a.0, b.0, s), lerp(a.1, b.1, s), lerp(a.2, b.2, s))
}

/// Translation (m) and rotation (deg) error of each pose against the ground truth at its time.
fn pose_errors(poses: &[StampedPose], gt: &[StampedPose]) -> Vec<(f64, f64)> {
    poses
        .iter()
        .filter_map(|p| {
            let g = &gt[nearest(gt, p.t, 1e-3)?].pose;
            Some((
                translation_error(&p.pose.translation, &g.translation),
                rotation_error_deg(&p.pose.rotation, &g.rotation),
            ))
        })
        .collect()
}

/// The `q` quantile of `values` (0 when empty).
fn quantile(values: impl Iterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A range `[lo, hi]` widened by `pad` of its span (at least `min_span` wide).
fn padded(lo: f64, hi: f64, pad: f64, min_span: f64) -> (f64, f64) {
    let span = (hi - lo).max(min_span);
    let mid = 0.5 * (lo + hi);
    (mid - span * (0.5 + pad), mid + span * (0.5 + pad))
}

fn trajectory(root: &Area<'_>, result: &ReplayResult, dataset: &Dataset) -> DrawResult<()> {
    let raw = result.get(Configuration::Raw).ok_or("no raw result")?;
    let ekf = result.get(Configuration::Calibrated).or_else(|| result.configurations.iter().skip(1).last());
    let raw_err: Vec<f64> = pose_errors(&raw.poses, &dataset.gt).iter().map(|e| e.0).collect();
    let scale = nice_ceiling(quantile(raw_err.iter().copied(), 0.95).max(1e-3));
    let (panels, bar) = root.split_horizontally(root.dim_in_pixel().0 - 130);
    let cells = panels.split_evenly((1, 2));
    // The view: the ground truth's extent plus a margin of three median raw errors.
    let margin = 3.0 * raw.evaluation.translation_m.median;
    let e = dataset.gt.iter().map(|p| p.pose.translation.y);
    let n = dataset.gt.iter().map(|p| p.pose.translation.x);
    let (e0, e1) = (e.clone().fold(f64::INFINITY, f64::min) - margin, e.fold(f64::NEG_INFINITY, f64::max) + margin);
    let (n0, n1) = (n.clone().fold(f64::INFINITY, f64::min) - margin, n.fold(f64::NEG_INFINITY, f64::max) + margin);
    let view = View { east: padded(e0, e1, 0.04, 1.0), north: padded(n0, n1, 0.04, 1.0) };
    top_down(&cells[0], "raw network", raw, dataset, view, scale)?;
    if let Some(ekf) = ekf {
        top_down(&cells[1], &format!("EKF, {} covariance", ekf.configuration.name()), ekf, dataset, view, scale)?;
    }
    colour_bar(&bar, scale)
}

/// The rounded-up 1, 2, 5 × 10ⁿ above `v`.
fn nice_ceiling(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * p).find(|c| *c >= v).unwrap_or(10.0 * p)
}

/// The data rectangle of the top-down plots (east and north ranges, m).
#[derive(Debug, Clone, Copy)]
struct View {
    east: (f64, f64),
    north: (f64, f64),
}

impl View {
    /// Widened so that one metre is as many pixels along both axes of a `px` plotting area.
    fn equal_aspect(self, px: (u32, u32)) -> View {
        let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
        let m = ((self.east.1 - self.east.0) / w).max((self.north.1 - self.north.0) / h);
        let centre = |r: (f64, f64), len: f64| ((r.0 + r.1 - len) / 2.0, (r.0 + r.1 + len) / 2.0);
        View { east: centre(self.east, m * w), north: centre(self.north, m * h) }
    }

    fn contains(&self, (e, n): (f64, f64)) -> bool {
        (self.east.0..=self.east.1).contains(&e) && (self.north.0..=self.north.1).contains(&n)
    }
}

fn build_top_down<'a, 'b>(area: &'a Area<'b>, title: &str, view: View) -> DrawResult<Chart<'a, 'b>> {
    let chart = ChartBuilder::on(area)
        .caption(title, (FONT, 24))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(view.east.0..view.east.1, view.north.0..view.north.1)?;
    Ok(chart)
}

fn top_down(
    area: &Area<'_>,
    title: &str,
    c: &ConfigResult,
    dataset: &Dataset,
    view: View,
    scale: f64,
) -> DrawResult<()> {
    // Measure the plotting area on a scratch buffer, then fit the view to it.
    let (w, h) = area.dim_in_pixel();
    let mut scratch = vec![0u8; w as usize * h as usize * 3];
    let px = {
        let probe = BitMapBackend::with_buffer(&mut scratch, (w, h)).into_drawing_area();
        build_top_down(&probe, title, view)?.plotting_area().dim_in_pixel()
    };
    let view = view.equal_aspect(px);
    let mut chart = build_top_down(area, title, view)?;
    chart
        .configure_mesh()
        .x_desc("east y (m)")
        .y_desc("north x (m)")
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let en = |p: &StampedPose| (p.pose.translation.y, p.pose.translation.x);
    chart
        .draw_series(LineSeries::new(dataset.gt.iter().map(en), GREY.stroke_width(3)))?
        .label("ground truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREY.stroke_width(3)));
    let errors = pose_errors(&c.poses, &dataset.gt);
    let points: Vec<((f64, f64), RGBColor)> =
        c.poses.iter().zip(&errors).map(|(p, e)| (en(p), error_colour(e.0 / scale))).collect();
    if c.configuration == Configuration::Raw {
        let visible = points.iter().filter(|(p, _)| view.contains(*p));
        chart
            .draw_series(visible.map(|(p, col)| Circle::new(*p, 3, col.filled())))?
            .label(format!(
                "prediction ({} outside the view)",
                points.iter().filter(|(p, _)| !view.contains(*p)).count()
            ))
            .legend(|(x, y)| Circle::new((x + 10, y), 4, error_colour(0.0).filled()));
    } else {
        let segments = points.windows(2).filter(|s| view.contains(s[0].0) && view.contains(s[1].0));
        chart
            .draw_series(segments.map(|s| PathElement::new(vec![s[0].0, s[1].0], s[1].1.stroke_width(3))))?
            .label("EKF estimate")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], error_colour(0.0).stroke_width(3)));
    }
    let every = (c.poses.len() / 40).max(1);
    let ellipses = c.poses.iter().zip(&c.position_variance).step_by(every).filter(|(p, _)| view.contains(en(p)));
    chart
        .draw_series(ellipses.map(|(p, v)| {
            let (e, n) = en(p);
            let (se, sn) = (v[1].max(0.0).sqrt(), v[0].max(0.0).sqrt());
            let ring: Vec<(f64, f64)> = (0..=48)
                .map(|i| f64::from(i) / 48.0 * std::f64::consts::TAU)
                .map(|a| (e + se * a.cos(), n + sn * a.sin()))
                .collect();
            PathElement::new(ring, ELLIPSE.stroke_width(1))
        }))?
        .label(format!("1σ ellipse (x/y), every {every} poses"))
        .legend(|(x, y)| Circle::new((x + 10, y), 6, ELLIPSE.stroke_width(1)));
    legend(&mut chart, 16, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

fn colour_bar(area: &Area<'_>, scale: f64) -> DrawResult<()> {
    let mut chart = ChartBuilder::on(area)
        .margin_top(60)
        .margin_bottom(70)
        .margin_right(10)
        .y_label_area_size(70)
        .caption("error (m)", (FONT, 18))
        .build_cartesian_2d(0.0..1.0, 0.0..scale)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .disable_y_mesh()
        .label_style((FONT, 15))
        .y_label_formatter(&|v| {
            let digits = (1.0 - scale.log10().floor()).max(0.0) as usize;
            let text = format!("{v:.digits$}");
            if (*v - scale).abs() < 1e-9 * scale { format!("≥{text}") } else { text }
        })
        .draw()?;
    let steps = 100;
    chart.draw_series((0..steps).map(|i| {
        let (a, b) = (f64::from(i) / f64::from(steps), f64::from(i + 1) / f64::from(steps));
        Rectangle::new([(0.0, a * scale), (1.0, b * scale)], error_colour((a + b) / 2.0).filled())
    }))?;
    Ok(())
}

/// Per frame: time since the first frame, the six signed errors (m, deg), the four learned σ.
fn error_rows(result: &ReplayResult, dataset: &Dataset) -> Vec<(f64, [f64; 6], [f64; 4])> {
    let t0 = dataset.gt.first().map_or(0.0, |p| p.t);
    result
        .samples
        .iter()
        .zip(&dataset.gt)
        .map(|(s, g)| {
            let mut e = s.error;
            for v in &mut e[3..] {
                *v = v.to_degrees();
            }
            let mut sigma = s.variance.map(|v| v.max(0.0).sqrt());
            sigma[3] = sigma[3].to_degrees();
            (g.t - t0, e, sigma)
        })
        .collect()
}

fn errors(root: &Area<'_>, result: &ReplayResult, dataset: &Dataset) -> DrawResult<()> {
    let rows = error_rows(result, dataset);
    let cells = root.split_evenly((4, 2));
    let t_end = rows.last().map_or(1.0, |r| r.0).max(1e-3);
    for axis in 0..4 {
        let comps: Vec<usize> = if axis < 3 { vec![axis] } else { vec![3, 4, 5] };
        let k = result.calibration_used[axis].sqrt();
        // One y range per axis for both columns: the larger of the errors' and the bands' 98th percentile.
        let err_q = quantile(rows.iter().flat_map(|r| comps.iter().map(|&c| r.1[c].abs())), 0.98);
        let band_q = quantile(rows.iter().map(|r| 2.0 * r.2[axis] * k.max(1.0)), 0.98);
        let y = nice_ceiling(err_q.max(band_q).max(1e-6));
        for (col, (factor, label, coverage)) in
            [(1.0, "learned σ", &result.coverage_learned), (k, "calibrated σ", &result.coverage_calibrated)]
                .into_iter()
                .enumerate()
        {
            let unit = if axis < 3 { "m" } else { "deg" };
            let title = format!(
                "{} error ({unit}), {label}: |e| ≤ σ for {:.0} %",
                AXES[axis],
                100.0 * coverage.one_sigma[axis]
            );
            let mut chart = ChartBuilder::on(&cells[axis * 2 + col])
                .caption(title, (FONT, 18))
                .margin(8)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_end, -y..y)?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc(format!("error ({unit})"))
                .label_style((FONT, 14))
                .axis_desc_style((FONT, 15))
                .draw()?;
            let upper = rows.iter().map(|r| (r.0, (r.2[axis] * factor).min(y)));
            let lower = rows.iter().rev().map(|r| (r.0, (-r.2[axis] * factor).max(-y)));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    upper.chain(lower).collect::<Vec<_>>(),
                    ELLIPSE.mix(0.25).filled(),
                )))?
                .label("±σ")
                .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], ELLIPSE.mix(0.25).filled()));
            for (j, &c) in comps.iter().enumerate() {
                let colour = [BLACK, RGBColor(200, 60, 40), RGBColor(40, 150, 60)][j];
                let pts =
                    rows.iter().filter(|r| r.1[c].abs() <= y).map(|r| Circle::new((r.0, r.1[c]), 2, colour.filled()));
                let name = if axis < 3 { "error".to_string() } else { format!("φ{}", ["x", "y", "z"][j]) };
                chart.draw_series(pts)?.label(name).legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()));
            }
            legend(&mut chart, 13, SeriesLabelPosition::UpperRight)?;
        }
    }
    Ok(())
}

/// The legend of every chart: `size` px labels at `position`, on a translucent white box.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, size: u32, position: SeriesLabelPosition) -> DrawResult<()> {
    chart
        .configure_series_labels()
        .label_font((FONT, size))
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn cdf(root: &Area<'_>, result: &ReplayResult, dataset: &Dataset) -> DrawResult<()> {
    let cells = root.split_evenly((1, 2));
    let per_config: Vec<(Configuration, Vec<(f64, f64)>)> =
        result.configurations.iter().map(|c| (c.configuration, pose_errors(&c.poses, &dataset.gt))).collect();
    for (panel, (what, unit)) in [("translation", "m"), ("rotation", "deg")].into_iter().enumerate() {
        let pick = |e: &(f64, f64)| if panel == 0 { e.0 } else { e.1 };
        let x_max =
            nice_ceiling(per_config.iter().map(|(_, e)| quantile(e.iter().map(pick), 0.99)).fold(1e-6, f64::max));
        let mut chart = ChartBuilder::on(&cells[panel])
            .caption(format!("{what} error CDF"), (FONT, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, 0.0..1.0)?;
        chart
            .configure_mesh()
            .x_desc(format!("{what} error ({unit})"))
            .y_desc("fraction of frames")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()?;
        for (c, errors) in &per_config {
            let mut v: Vec<f64> = errors.iter().map(pick).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len().max(1) as f64;
            let colour = CONFIG_COLOURS[Configuration::EKF.iter().position(|e| e == c).map_or(0, |i| i + 1)];
            let steps = v.iter().enumerate().map(|(i, &x)| (x.min(x_max), (i + 1) as f64 / n));
            let name = if *c == Configuration::Raw { "raw network".to_string() } else { format!("EKF {}", c.name()) };
            chart
                .draw_series(LineSeries::new(std::iter::once((0.0, 0.0)).chain(steps), colour.stroke_width(2)))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        legend(&mut chart, 16, SeriesLabelPosition::LowerRight)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_and_helpers() {
        assert_eq!(error_colour(0.0), RGBColor(30, 170, 60));
        assert_eq!(error_colour(0.5), RGBColor(250, 210, 0));
        assert_eq!(error_colour(2.0), RGBColor(215, 25, 30));
        assert_eq!(error_colour(f64::NAN), RGBColor(215, 25, 30));
        assert_eq!(nice_ceiling(0.31), 0.5);
        assert_eq!(nice_ceiling(7.0), 10.0);
        assert_eq!(quantile([3.0, 1.0, 2.0].into_iter(), 0.5), 2.0);
        let v = View { east: (0.0, 10.0), north: (0.0, 1.0) }.equal_aspect((100, 100));
        assert!((v.north.1 - v.north.0 - 10.0).abs() < 1e-12 && (v.north.0 + 4.5).abs() < 1e-12);
    }
}
