//! The error-against-run-time report (`pbgi-report`): the pure part. The binary runs the
//! renders and measures them; this module turns the measured points into the equal-error
//! speed-ups of PBGI over its baselines (the path tracer `pbgi-reference` and, when it is
//! timed, Mitsuba 3), the CSV, the markdown table and the log-log SVG plot, so that every
//! number can be checked by a unit test.
//!
//! **Equal-error speed-up.** A baseline's points (time, error) form a curve. For a PBGI
//! point of error e, the baseline's time to reach e is read off that curve by linear
//! interpolation in log-log space between the two baseline points whose errors bracket e
//! (the first such segment in time order, so a curve flattened by the reference's own
//! noise still answers). Outside the measured range the curve is extended with the Monte
//! Carlo power law error ∝ t^p, p = −½ for RMSE and mean relative error and −1 for relMSE
//! ([`Metric::exponent`]), anchored at the baseline point of lowest (below the range) or
//! highest (above it) error; such speed-ups are marked extrapolated. The speed-up is that
//! time divided by the PBGI point's time. Both baselines follow the same rule.

use anyhow::{Context, anyhow, bail};
use std::fmt::Write as _;
use std::path::Path;

/// The error measure the speed-up and the plot use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    MeanRelative,
    Rmse,
    Relmse,
}

impl Metric {
    pub const ALL: [Metric; 3] = [Metric::MeanRelative, Metric::Rmse, Metric::Relmse];

    /// The name used on the command line and in the CSV header.
    pub fn key(self) -> &'static str {
        match self {
            Metric::MeanRelative => "mean_relative",
            Metric::Rmse => "rmse",
            Metric::Relmse => "relmse",
        }
    }

    /// Human-readable name (axis label).
    pub fn label(self) -> &'static str {
        match self {
            Metric::MeanRelative => "mean relative error",
            Metric::Rmse => "RMSE",
            Metric::Relmse => "relMSE",
        }
    }

    /// The exponent p of an unbiased Monte Carlo estimator's error ∝ t^p: −½ for errors
    /// that scale as a standard deviation, −1 for those that scale as a variance.
    pub fn exponent(self) -> f64 {
        match self {
            Metric::MeanRelative | Metric::Rmse => -0.5,
            Metric::Relmse => -1.0,
        }
    }

    pub fn value(self, e: &Errors) -> f64 {
        match self {
            Metric::MeanRelative => e.mean_relative,
            Metric::Rmse => e.rmse,
            Metric::Relmse => e.relmse,
        }
    }
}

impl std::str::FromStr for Metric {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> anyhow::Result<Self> {
        let key = s.trim().replace('-', "_");
        Metric::ALL.into_iter().find(|m| m.key() == key).ok_or_else(|| {
            anyhow!("unknown metric `{s}` (expected one of {})", Metric::ALL.map(|m| m.key()).join(", "))
        })
    }
}

/// The errors of one image against the reference (beauty layer).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Errors {
    pub mean_relative: f64,
    pub rmse: f64,
    pub relmse: f64,
}

/// Which renderer made a point.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Method {
    /// gather, with the label of its flag set (variant).
    Pbgi { variant: String },
    /// pbgi-reference at a low spp.
    PathTracer,
    /// Mitsuba 3 (scripts/mitsuba_render.py), with the variant it ran (`llvm_ad_rgb`, ...).
    Mitsuba { variant: String },
}

impl Method {
    /// The PBGI variant's label, or the baseline's name.
    pub fn name(&self) -> &str {
        match self {
            Method::Pbgi { variant } => variant,
            Method::PathTracer => "path-tracer",
            Method::Mitsuba { .. } => "mitsuba",
        }
    }

    /// The CSV's `method` column.
    pub fn key(&self) -> &'static str {
        match self {
            Method::Pbgi { .. } => "pbgi",
            Method::PathTracer => "path-tracer",
            Method::Mitsuba { .. } => "mitsuba",
        }
    }

    /// The CSV's `variant` column: gather's flag set or Mitsuba's variant.
    pub fn variant(&self) -> &str {
        match self {
            Method::Pbgi { variant } | Method::Mitsuba { variant } => variant,
            Method::PathTracer => "",
        }
    }

    /// How the table and the summaries name it: `pbgi`, `path-tracer`, `mitsuba (llvm_ad_rgb)`.
    pub fn label(&self) -> String {
        match self {
            Method::Mitsuba { variant } => format!("mitsuba ({variant})"),
            _ => self.name().to_owned(),
        }
    }

    /// The baseline this method is, None for PBGI.
    pub fn baseline(&self) -> Option<Baseline> {
        match self {
            Method::Pbgi { .. } => None,
            Method::PathTracer => Some(Baseline::PathTracer),
            Method::Mitsuba { .. } => Some(Baseline::Mitsuba),
        }
    }
}

/// A renderer PBGI is compared with at equal error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    PathTracer,
    Mitsuba,
}

/// How the report words a baseline.
struct Words {
    /// What PBGI is faster than: "path tracing".
    title: &'static str,
    /// The renderer: "path tracer".
    name: &'static str,
    /// "the path tracer's".
    possessive: &'static str,
    /// As an adjective: "path-tracer".
    adjective: &'static str,
    /// In table headers: "PT".
    short: &'static str,
}

impl Baseline {
    fn words(self) -> Words {
        match self {
            Baseline::PathTracer => Words {
                title: "path tracing",
                name: "path tracer",
                possessive: "the path tracer's",
                adjective: "path-tracer",
                short: "PT",
            },
            Baseline::Mitsuba => Words {
                title: "Mitsuba 3",
                name: "Mitsuba",
                possessive: "Mitsuba's",
                adjective: "Mitsuba",
                short: "Mitsuba",
            },
        }
    }
}

/// One measured render.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub method: Method,
    /// gather's maximal solid angle (sr); None for the baselines.
    pub max_solid_angle: Option<f64>,
    /// gather's microbuffer resolution R; None for the baselines.
    pub resolution: Option<u32>,
    pub spp: u32,
    pub seed: u64,
    /// The variant's extra gather flags, as given.
    pub flags: String,
    /// Wall clock of the whole process (start, load, render, write), seconds.
    pub wall_s: f64,
    /// The render alone, as the renderer's own JSON records it, seconds.
    pub render_s: f64,
    pub errors: Errors,
    /// gather at the scene's own settings (the ones `make render` uses).
    pub is_default: bool,
}

impl Point {
    pub fn is_pbgi(&self) -> bool {
        self.method.baseline().is_none()
    }

    pub fn is_from(&self, baseline: Baseline) -> bool {
        self.method.baseline() == Some(baseline)
    }

    pub fn time(&self, clock: Clock) -> f64 {
        match clock {
            Clock::Wall => self.wall_s,
            Clock::Render => self.render_s,
        }
    }
}

/// Which of a point's two times.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    Wall,
    Render,
}

/// How a time was read off a baseline's curve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Basis {
    /// Between two measured points.
    Interpolated,
    /// Beyond the measured points, along the Monte Carlo power law.
    Extrapolated,
}

impl Basis {
    pub fn key(self) -> &'static str {
        match self {
            Basis::Interpolated => "interpolated",
            Basis::Extrapolated => "extrapolated",
        }
    }
}

/// A baseline's error against time, as measured points sorted by time.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    points: Vec<(f64, f64)>,
    exponent: f64,
}

fn usable(t: f64, e: f64) -> bool {
    t.is_finite() && e.is_finite() && t > 0.0 && e > 0.0
}

impl Curve {
    /// A curve through `(time, error)` points (unusable ones — non-finite or not positive
    /// — dropped); `exponent` is the power law used outside them.
    pub fn new(points: &[(f64, f64)], exponent: f64) -> Option<Curve> {
        let mut points: Vec<(f64, f64)> = points.iter().copied().filter(|&(t, e)| usable(t, e)).collect();
        if points.is_empty() || !(exponent < 0.0) {
            return None;
        }
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        Some(Curve { points, exponent })
    }

    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }

    /// The time at which the curve reaches `error`.
    pub fn time_at(&self, error: f64) -> Option<(f64, Basis)> {
        if !(error > 0.0) || !error.is_finite() {
            return None;
        }
        let p = &self.points;
        if let Some(&(t, _)) = p.iter().find(|&&(_, e)| e == error) {
            return Some((t, if p.len() > 1 { Basis::Interpolated } else { Basis::Extrapolated }));
        }
        for w in p.windows(2) {
            let ((t0, e0), (t1, e1)) = (w[0], w[1]);
            if (e0 - error) * (e1 - error) < 0.0 {
                let f = (error.ln() - e0.ln()) / (e1.ln() - e0.ln());
                return Some(((t0.ln() + f * (t1.ln() - t0.ln())).exp(), Basis::Interpolated));
            }
        }
        // Outside the measured errors: along error ∝ t^p from the nearest end.
        let lowest = p.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1))?;
        let highest = p.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1))?;
        let (t0, e0) = if error < lowest.1 { lowest } else { highest };
        Some((t0 * (error / e0).powf(1.0 / self.exponent), Basis::Extrapolated))
    }
}

/// Least-squares fit of log(error) = log(a) + p·log(t): returns (p, a). Needs two
/// distinct times.
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let logs: Vec<(f64, f64)> = points.iter().filter(|&&(t, e)| usable(t, e)).map(|&(t, e)| (t.ln(), e.ln())).collect();
    let n = logs.len() as f64;
    if logs.len() < 2 {
        return None;
    }
    let (mx, my) = (logs.iter().map(|l| l.0).sum::<f64>() / n, logs.iter().map(|l| l.1).sum::<f64>() / n);
    let sxx: f64 = logs.iter().map(|l| (l.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|l| (l.0 - mx) * (l.1 - my)).sum();
    if !(sxx > 0.0) {
        return None;
    }
    let p = sxy / sxx;
    Some((p, (my - p * mx).exp()))
}

/// The equal-error comparison of one PBGI point with a baseline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedUp {
    /// The baseline's time to the same error, seconds.
    pub baseline_time: f64,
    /// baseline_time over the PBGI point's time.
    pub factor: f64,
    pub basis: Basis,
}

/// `baseline`'s curve of `metric` against `clock`.
pub fn baseline_curve(points: &[Point], baseline: Baseline, metric: Metric, clock: Clock) -> Option<Curve> {
    let pts: Vec<(f64, f64)> =
        points.iter().filter(|p| p.is_from(baseline)).map(|p| (p.time(clock), metric.value(&p.errors))).collect();
    Curve::new(&pts, metric.exponent())
}

pub fn speed_up(curve: &Curve, point: &Point, metric: Metric, clock: Clock) -> Option<SpeedUp> {
    let t = point.time(clock);
    if !(t > 0.0) {
        return None;
    }
    let (baseline_time, basis) = curve.time_at(metric.value(&point.errors))?;
    Some(SpeedUp { baseline_time, factor: baseline_time / t, basis })
}

/// PBGI against one baseline: speed-ups per point (None for the baselines' own points
/// and where the baseline has no curve), on both clocks.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub baseline: Baseline,
    pub wall: Vec<Option<SpeedUp>>,
    pub render: Vec<Option<SpeedUp>>,
    /// Fitted exponent of the baseline's error against wall time (≈ metric.exponent()
    /// when the reference is converged enough).
    pub exponent: Option<f64>,
    /// Whether the baseline has points at all.
    pub measured: bool,
}

impl Comparison {
    pub fn new(points: &[Point], baseline: Baseline, metric: Metric) -> Comparison {
        let per_clock = |clock| {
            let curve = baseline_curve(points, baseline, metric, clock);
            points
                .iter()
                .map(|p| if p.is_pbgi() { curve.as_ref().and_then(|c| speed_up(c, p, metric, clock)) } else { None })
                .collect()
        };
        let own: Vec<(f64, f64)> =
            points.iter().filter(|p| p.is_from(baseline)).map(|p| (p.wall_s, metric.value(&p.errors))).collect();
        Comparison {
            baseline,
            wall: per_clock(Clock::Wall),
            render: per_clock(Clock::Render),
            exponent: fit_power_law(&own).map(|f| f.0),
            measured: !own.is_empty(),
        }
    }

    /// Index of the PBGI point with the largest wall-clock speed-up.
    pub fn best(&self) -> Option<usize> {
        (0..self.wall.len()).filter(|&i| self.wall[i].is_some()).max_by(|&a, &b| {
            let f = |i: usize| self.wall[i].map_or(f64::NEG_INFINITY, |s| s.factor);
            f(a).total_cmp(&f(b))
        })
    }

    /// The summary lines: best and default speed-ups, the baseline's fitted exponent.
    fn summary(&self, points: &[Point], metric: Metric, default: Option<usize>) -> Vec<String> {
        let (b, words) = (self.baseline, self.baseline.words());
        let describe = |i: usize, what: &str| -> String {
            let p = &points[i];
            let (Some(w), r) = (self.wall[i], self.render[i]) else {
                return format!("{what}: no {} curve", words.adjective);
            };
            let render = r.map_or(String::new(), |r| format!("; render-only {}×", sig(r.factor, 3)));
            format!(
                "{what} ({}): {}× wall clock ({} s against {} {} s at {} {}{}{render})",
                settings(p),
                sig(w.factor, 3),
                sig(p.wall_s, 3),
                words.possessive,
                sig(w.baseline_time, 3),
                metric.label(),
                sig(metric.value(&p.errors), 3),
                if w.basis == Basis::Extrapolated {
                    format!(", {} time extrapolated", words.adjective)
                } else {
                    String::new()
                },
            )
        };
        let variants = variants_of(points, b);
        let of = if variants.is_empty() { String::new() } else { format!("{}; ", variants.join(", ")) };
        let mut out = vec![format!("Equal-error speed-up of PBGI over {} ({of}{}):", words.title, metric.label())];
        match self.best() {
            Some(i) => out.push(format!("- {}", describe(i, "best"))),
            None => out.push(format!("- no PBGI point could be compared (no {} points)", words.adjective)),
        }
        if let Some(i) = default {
            out.push(format!("- {}", describe(i, "default settings")));
        }
        if let Some(p) = self.exponent {
            out.push(format!(
                "- {}: {} ∝ t^{:.2} (fitted; an unbiased estimator against a converged reference gives {:.2})",
                words.name,
                metric.label(),
                p,
                metric.exponent()
            ));
        }
        out
    }
}

/// The variants `baseline`'s points name (Mitsuba's), in order of first appearance.
fn variants_of(points: &[Point], baseline: Baseline) -> Vec<&str> {
    let mut variants: Vec<&str> = Vec::new();
    for p in points.iter().filter(|p| p.is_from(baseline) && !p.method.variant().is_empty()) {
        if !variants.contains(&p.method.variant()) {
            variants.push(p.method.variant());
        }
    }
    variants
}

/// Everything derived from the points: PBGI against each baseline.
#[derive(Clone, Debug, PartialEq)]
pub struct Analysis {
    pub metric: Metric,
    pub pt: Comparison,
    pub mitsuba: Comparison,
}

pub fn analyse(points: &[Point], metric: Metric) -> Analysis {
    Analysis {
        metric,
        pt: Comparison::new(points, Baseline::PathTracer, metric),
        mitsuba: Comparison::new(points, Baseline::Mitsuba, metric),
    }
}

impl Analysis {
    /// The comparisons the report shows: the path tracer always, Mitsuba when measured.
    pub fn shown(&self) -> Vec<&Comparison> {
        let mut v = vec![&self.pt];
        if self.mitsuba.measured {
            v.push(&self.mitsuba);
        }
        v
    }

    /// Index of the first default-settings PBGI point.
    pub fn default_point(&self, points: &[Point]) -> Option<usize> {
        points.iter().position(|p| p.is_default && p.is_pbgi())
    }

    /// The summary lines of every shown comparison.
    pub fn summary(&self, points: &[Point]) -> Vec<String> {
        let default = self.default_point(points);
        self.shown().iter().flat_map(|c| c.summary(points, self.metric, default)).collect()
    }
}

/// "pbgi, σ 0.1 sr, R 16, 4 spp" or "path-tracer, 256 spp".
pub fn settings(p: &Point) -> String {
    let mut parts = vec![p.method.label()];
    if let Some(s) = p.max_solid_angle {
        parts.push(format!("σ {} sr", sig(s, 3)));
    }
    if let Some(r) = p.resolution {
        parts.push(format!("R {r}"));
    }
    parts.push(format!("{} spp", p.spp));
    parts.join(", ")
}

/// `x` with `digits` significant digits, without exponent for ordinary magnitudes.
pub fn sig(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".to_owned();
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..=6).contains(&mag) {
        return format!("{:.*e}", digits.saturating_sub(1), x);
    }
    let decimals = (digits as i32 - 1 - mag).max(0) as usize;
    format!("{x:.decimals$}")
}

/// Quotes a CSV field when it needs it (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_owned() }
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

/// The CSV: one line per point, full precision, with the speed-ups of `analysis` over
/// each baseline (the Mitsuba columns are empty when Mitsuba was not timed).
pub fn csv(points: &[Point], analysis: &Analysis) -> String {
    let m = analysis.metric.key();
    let mut out = String::from(
        "method,variant,max_solid_angle,resolution,spp,seed,flags,wall_s,render_s,mean_relative,rmse,relmse,\
         default,speedup_metric,pt_wall_s_at_equal_error,speedup_wall,pt_render_s_at_equal_error,speedup_render,basis,\
         mitsuba_wall_s_at_equal_error,speedup_wall_over_mitsuba,mitsuba_render_s_at_equal_error,\
         speedup_render_over_mitsuba,basis_mitsuba\n",
    );
    for (i, p) in points.iter().enumerate() {
        let mut fields = vec![
            p.method.key().to_owned(),
            p.method.variant().to_owned(),
            opt(p.max_solid_angle),
            opt(p.resolution),
            p.spp.to_string(),
            p.seed.to_string(),
            p.flags.clone(),
            p.wall_s.to_string(),
            p.render_s.to_string(),
            p.errors.mean_relative.to_string(),
            p.errors.rmse.to_string(),
            p.errors.relmse.to_string(),
            p.is_default.to_string(),
            if p.is_pbgi() { m.to_owned() } else { String::new() },
        ];
        for c in [&analysis.pt, &analysis.mitsuba] {
            let (w, r) = (c.wall[i], c.render[i]);
            fields.extend([
                opt(w.map(|s| s.baseline_time)),
                opt(w.map(|s| s.factor)),
                opt(r.map(|s| s.baseline_time)),
                opt(r.map(|s| s.factor)),
                w.map_or(String::new(), |s| s.basis.key().to_owned()),
            ]);
        }
        let line: Vec<String> = fields.iter().map(|f| csv_field(f)).collect();
        out.push_str(&line.join(","));
        out.push('\n');
    }
    out
}

/// Order of the table: the path tracer by spp, Mitsuba by spp, then each PBGI variant
/// (in order of first appearance) by wall time.
pub fn table_order(points: &[Point]) -> Vec<usize> {
    let mut variants: Vec<&str> = Vec::new();
    for p in points.iter().filter(|p| p.is_pbgi()) {
        if !variants.contains(&p.method.name()) {
            variants.push(p.method.name());
        }
    }
    let rank = |p: &Point| match p.method.baseline() {
        Some(Baseline::PathTracer) => 0,
        Some(Baseline::Mitsuba) => 1,
        None => 2 + variants.iter().position(|v| *v == p.method.name()).unwrap_or(0),
    };
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        let (pa, pb) = (&points[a], &points[b]);
        rank(pa).cmp(&rank(pb)).then(if pa.is_pbgi() { pa.wall_s.total_cmp(&pb.wall_s) } else { pa.spp.cmp(&pb.spp) })
    });
    order
}

/// The markdown report: a header paragraph (`context`), the table, the summary.
pub fn markdown(points: &[Point], analysis: &Analysis, context: &[String]) -> String {
    let mut out = String::from("# Error against run time\n\n");
    for line in context {
        out.push_str(line);
        out.push('\n');
    }
    let metric = analysis.metric.label();
    let shown = analysis.shown();
    out.push_str("\n| method | σ (sr) | R | spp | wall (s) | render (s) | mean rel. | RMSE | relMSE |");
    for c in &shown {
        let over = if shown.len() > 1 { format!(" over {}", c.baseline.words().short) } else { String::new() };
        let _ = write!(
            out,
            " {} wall (s) at equal {metric} | speed-up{over} (wall) | speed-up{over} (render) |",
            c.baseline.words().short
        );
    }
    out.push_str("\n|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    out.push_str(&"---:|".repeat(3 * shown.len()));
    out.push('\n');
    let mut extrapolated = false;
    let mut mark = |s: Option<SpeedUp>| match s {
        Some(s) if s.basis == Basis::Extrapolated => {
            extrapolated = true;
            format!("{}×†", sig(s.factor, 3))
        }
        Some(s) => format!("{}×", sig(s.factor, 3)),
        None => String::new(),
    };
    for i in table_order(points) {
        let p = &points[i];
        let name = if p.is_default { format!("{} (default)", p.method.label()) } else { p.method.label() };
        let _ = write!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |",
            p.max_solid_angle.map_or(String::new(), |s| sig(s, 3)),
            opt(p.resolution),
            p.spp,
            sig(p.wall_s, 3),
            sig(p.render_s, 3),
            sig(p.errors.mean_relative, 3),
            sig(p.errors.rmse, 3),
            sig(p.errors.relmse, 3),
        );
        for c in &shown {
            let time = c.wall[i].map_or(String::new(), |s| sig(s.baseline_time, 3));
            let _ = write!(out, " {time} | {} | {} |", mark(c.wall[i]), mark(c.render[i]));
        }
        out.push('\n');
    }
    if extrapolated {
        let whose = if let [only] = shown[..] { only.baseline.words().possessive } else { "the baseline's" };
        let _ = writeln!(
            out,
            "\n† beyond {whose} measured errors: its time follows {metric} ∝ t^{} from its nearest point.",
            analysis.metric.exponent()
        );
    }
    out.push('\n');
    for line in analysis.summary(points) {
        out.push_str(&line);
        out.push('\n');
    }
    out
}

/// The plot: log-log `metric` against wall time, each baseline (the path tracer, Mitsuba)
/// as a thick line through its points, each PBGI variant and resolution as a line through
/// its solid angles, the default setting ringed.
pub fn svg(points: &[Point], metric: Metric, title: &str) -> anyhow::Result<String> {
    use plotters::prelude::*;
    let mut xy: Vec<(f64, f64)> =
        points.iter().map(|p| (p.wall_s, metric.value(&p.errors))).filter(|&(t, e)| usable(t, e)).collect();
    // Where a baseline would reach the lowest PBGI error beyond its own points: the axes
    // take it in, and a thin line shows the power law used there.
    let lowest_pbgi = points
        .iter()
        .filter(|p| p.is_pbgi())
        .map(|p| metric.value(&p.errors))
        .filter(|&e| e > 0.0)
        .min_by(f64::total_cmp);
    let extensions: Vec<Vec<(f64, f64)>> = BASELINES
        .iter()
        .map(|&(b, _)| {
            let c = baseline_curve(points, b, metric, Clock::Wall)?;
            let low = c.points().iter().copied().min_by(|a, b| a.1.total_cmp(&b.1))?;
            let min = lowest_pbgi.filter(|&m| m < low.1)?;
            let (t, _) = c.time_at(min)?;
            Some(vec![low, (t, min)])
        })
        .map(Option::unwrap_or_default)
        .collect();
    xy.extend(extensions.iter().filter_map(|e| e.last().copied()));
    if xy.is_empty() {
        bail!("no point with a positive time and error to plot");
    }
    // Whole decades, so that the log axes get labels in every decade.
    let bounds = |f: fn(&(f64, f64)) -> f64| {
        let lo = xy.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = xy.iter().map(f).fold(0.0, f64::max);
        (10f64.powf((lo.log10() - 0.05).floor()), 10f64.powf((hi.log10() + 0.05).ceil()))
    };
    let (x0, x1) = bounds(|p| p.0);
    let (y0, y1) = bounds(|p| p.1);
    let mut text = String::new();
    let err = |e: &dyn std::fmt::Display| anyhow!("cannot draw the plot: {e}");
    {
        let root = SVGBackend::with_string(&mut text, (900, 620)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(
                (x0..x1)
                    .log_scale()
                    .with_key_points(ticks(x0, x1, &[1.0, 2.0, 5.0]))
                    .with_light_points(ticks(x0, x1, &LIGHT)),
                (y0..y1)
                    .log_scale()
                    .with_key_points(ticks(y0, y1, &[1.0, 2.0, 5.0]))
                    .with_light_points(ticks(y0, y1, &LIGHT)),
            )
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("wall-clock time per image (s, log)")
            .y_desc(format!("{} against the reference (log)", metric.label()))
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .draw()
            .map_err(|e| err(&e))?;

        for (&(baseline, color), extension) in BASELINES.iter().zip(extensions) {
            let mut own: Vec<&Point> =
                points.iter().filter(|p| p.is_from(baseline) && usable(p.wall_s, metric.value(&p.errors))).collect();
            if own.is_empty() {
                continue;
            }
            own.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
            let line: Vec<(f64, f64)> = own.iter().map(|p| (p.wall_s, metric.value(&p.errors))).collect();
            let name = baseline.words().name;
            let series = match variants_of(points, baseline).as_slice() {
                [] => name.to_owned(),
                v => format!("{name} {}", v.join(", ")),
            };
            let style = ShapeStyle { color: color.to_rgba(), filled: false, stroke_width: 2 };
            chart
                .draw_series(LineSeries::new(line, style).point_size(4))
                .map_err(|e| err(&e))?
                .label(format!("{series} (spp sweep)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            chart
                .draw_series(own.iter().map(|p| {
                    let at = (p.wall_s, metric.value(&p.errors));
                    EmptyElement::at(at)
                        + Text::new(format!("{} spp", p.spp), (8, 2), ("sans-serif", 12).into_font().color(&color))
                }))
                .map_err(|e| err(&e))?;
            if !extension.is_empty() {
                let style = ShapeStyle { color: color.mix(0.45), filled: false, stroke_width: 1 };
                chart
                    .draw_series(LineSeries::new(extension, style))
                    .map_err(|e| err(&e))?
                    .label(format!("{} extrapolated (error ∝ t^{})", name, metric.exponent()))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
        }

        // One series per (variant, R), through its solid angles in time order.
        let mut groups: Vec<(String, Option<u32>)> = Vec::new();
        for p in points.iter().filter(|p| p.is_pbgi()) {
            let key = (p.method.name().to_owned(), p.resolution);
            if !groups.contains(&key) {
                groups.push(key);
            }
        }
        for (k, (variant, resolution)) in groups.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            let mut members: Vec<&Point> = points
                .iter()
                .filter(|p| p.is_pbgi() && p.method.name() == variant && p.resolution == *resolution)
                .collect();
            members.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
            let line: Vec<(f64, f64)> =
                members.iter().map(|p| (p.wall_s, metric.value(&p.errors))).filter(|&(t, e)| usable(t, e)).collect();
            let label = match resolution {
                Some(r) => format!("{variant}, R {r} (σ sweep)"),
                None => variant.clone(),
            };
            let style = ShapeStyle { color, filled: true, stroke_width: 1 };
            chart
                .draw_series(LineSeries::new(line.clone(), style.stroke_width(1)))
                .map_err(|e| err(&e))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, style));
            chart.draw_series(line.iter().map(|&c| Circle::new(c, 4, style))).map_err(|e| err(&e))?;
        }
        let defaults: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.is_default && p.is_pbgi())
            .map(|p| (p.wall_s, metric.value(&p.errors)))
            .filter(|&(t, e)| usable(t, e))
            .collect();
        if !defaults.is_empty() {
            let ring = ShapeStyle { color: RED.to_rgba(), filled: false, stroke_width: 2 };
            chart
                .draw_series(defaults.iter().map(|&c| Circle::new(c, 8, ring)))
                .map_err(|e| err(&e))?
                .label("default settings")
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, ring));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    Ok(text)
}

/// The baselines in the plot and their colours (black; a slate blue that Palette99, which
/// colours the PBGI series, does not use).
const BASELINES: [(Baseline, plotters::style::RGBColor); 2] =
    [(Baseline::PathTracer, plotters::style::BLACK), (Baseline::Mitsuba, plotters::style::RGBColor(70, 70, 160))];

const LIGHT: [f64; 9] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0];

/// A tick's number, shortest form ("0.05", "2", "1e-5").
fn tick_label(v: f64) -> String {
    sig(v, 3).parse::<f64>().map_or_else(|_| sig(v, 3), |r| r.to_string())
}

/// The values m·10^k (m from `mantissas`) within [lo, hi]: a log axis's ticks.
fn ticks(lo: f64, hi: f64, mantissas: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return out;
    }
    for k in lo.log10().floor() as i32..=hi.log10().ceil() as i32 {
        for m in mantissas {
            let v = m * 10f64.powi(k);
            if v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9) {
                out.push(v);
            }
        }
    }
    out
}

/// A comma-separated list of positive numbers ("0.4,0.2,0.1").
pub fn parse_list<T: std::str::FromStr + PartialOrd + Default>(s: &str, what: &str) -> anyhow::Result<Vec<T>> {
    let items: Vec<&str> = s.split(',').map(str::trim).filter(|x| !x.is_empty()).collect();
    if items.is_empty() {
        bail!("{what} {s:?}: expected a comma-separated list, e.g. 1,2,4");
    }
    items
        .iter()
        .map(|x| match x.parse::<T>() {
            Ok(v) if v > T::default() => Ok(v),
            _ => bail!("{what} {s:?}: `{x}` is not a positive number"),
        })
        .collect()
}

/// A named set of extra gather flags: `label:--flag value ...` (split at white space;
/// no quoting).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Variant {
    pub label: String,
    pub flags: Vec<String>,
}

/// Flags a variant may not set: the report sets them itself for every point.
const RESERVED: [&str; 7] = ["--max-solid-angle", "--resolution", "--spp", "--out", "-o", "--shot", "--shots"];

pub fn parse_variant(s: &str) -> anyhow::Result<Variant> {
    let (label, flags) = s
        .split_once(':')
        .with_context(|| format!("--variant {s:?}: expected LABEL:FLAGS, e.g. 'factorized:--factorized'"))?;
    let label = label.trim();
    if label.is_empty() || !label.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
        bail!("--variant {s:?}: the label must be letters, digits, '-', '_' or '.' (it names folders)");
    }
    if label == "path-tracer" || label == "mitsuba" {
        bail!("--variant {s:?}: `{label}` names a baseline's points");
    }
    let flags: Vec<String> = flags.split_whitespace().map(str::to_owned).collect();
    if let Some(f) = flags.iter().find(|f| RESERVED.contains(&f.split('=').next().unwrap_or(f))) {
        bail!("--variant {s:?}: {f} is set by the sweep itself");
    }
    Ok(Variant { label: label.to_owned(), flags })
}

/// What `scripts/mitsuba_render.py` reports of one render: the JSON object on the last
/// line of its stdout that holds one (Mitsuba may log lines of its own before it).
#[derive(Clone, Debug, PartialEq)]
pub struct MitsubaRun {
    /// The Mitsuba variant it rendered with (`llvm_ad_rgb`, `scalar_rgb`, ...).
    pub variant: String,
    pub spp: u32,
    /// The script's own seconds: scene loading, render (JIT compilation included), EXR.
    pub seconds: f64,
    pub size: (u32, u32),
    /// The line as printed.
    pub json: String,
}

pub fn parse_mitsuba_run(stdout: &str) -> anyhow::Result<MitsubaRun> {
    let line = stdout
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('{'))
        .context("mitsuba_render.py printed no JSON line")?;
    let v: serde_json::Value =
        serde_json::from_str(line).with_context(|| format!("mitsuba_render.py printed {line:?}: not valid JSON"))?;
    let field = |k: &str| v.get(k).with_context(|| format!("mitsuba_render.py printed no `{k}`: {line}"));
    let count = |x: &serde_json::Value, k: &str| {
        x.as_u64().and_then(|n| u32::try_from(n).ok()).with_context(|| format!("mitsuba_render.py: `{k}` is {x}"))
    };
    let variant = field("variant")?.as_str().filter(|s| !s.is_empty()).context("mitsuba_render.py: no variant name")?;
    let seconds = field("seconds")?.as_f64().filter(|s| s.is_finite() && *s >= 0.0);
    let size = match field("size")?.as_array().map(Vec::as_slice) {
        Some([w, h]) => (count(w, "size")?, count(h, "size")?),
        _ => bail!("mitsuba_render.py: `size` is not [width, height]: {line}"),
    };
    Ok(MitsubaRun {
        variant: variant.to_owned(),
        spp: count(field("spp")?, "spp")?,
        seconds: seconds.with_context(|| format!("mitsuba_render.py: `seconds` is not a time: {line}"))?,
        size,
        json: line.to_owned(),
    })
}

/// `a`'s items spread evenly among `b`'s, in order: `a` first, then about every
/// len(b)/len(a) items of `b` one of `a`'s.
pub fn interleave<T>(a: Vec<T>, b: Vec<T>) -> Vec<T> {
    let (na, nb) = (a.len(), b.len());
    let mut out = Vec::with_capacity(na + nb);
    let (mut a, mut b) = (a.into_iter(), b.into_iter());
    for k in 0..na {
        out.extend(a.next());
        // b's items before a's next one: up to ⌊(k + 1)·nb / na⌋ in all.
        let upto = (k + 1) * nb / na;
        while out.len() - (k + 1) < upto {
            match b.next() {
                Some(x) => out.push(x),
                None => break,
            }
        }
    }
    out.extend(b);
    out
}

/// A JSON file (a stage's record), with its path in the error.
pub fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not valid JSON", path.display()))
}

/// Whether the path-traced reference at `exr` has the size, path length (`max_depth`)
/// and at least `min_spp` samples asked for, by the `.json` record pbgi-reference
/// writes beside it: Ok(what it is), or Err(why not). Without a readable record it
/// fits, its spp unknown (said in the Ok text), unless `need_record`.
pub fn reference_fits(
    exr: &Path,
    size: (u32, u32),
    max_depth: i32,
    min_spp: u32,
    need_record: bool,
) -> Result<String, String> {
    if !exr.is_file() {
        return Err(format!("{} does not exist", exr.display()));
    }
    let json = exr.with_extension("json");
    let Ok(v) = read_json(&json) else {
        let what = format!("no readable {}: spp and path length unknown", json.display());
        return if need_record {
            Err(format!("{}: {what}", exr.display()))
        } else {
            Ok(format!("{} ({what})", exr.display()))
        };
    };
    let get = |k: &str| v.get(k).and_then(serde_json::Value::as_i64);
    let opt = |v: Option<i64>| v.map_or("?".to_owned(), |v| v.to_string());
    let (w, h, spp, depth) = (get("width"), get("height"), get("spp"), get("max_depth"));
    if (w, h) != (Some(i64::from(size.0)), Some(i64::from(size.1))) {
        return Err(format!("{} is {}x{}, not {}x{}", exr.display(), opt(w), opt(h), size.0, size.1));
    }
    if depth != Some(i64::from(max_depth)) {
        return Err(format!("{} has max_depth {}, not {max_depth}", exr.display(), opt(depth)));
    }
    match spp {
        Some(s) if s >= i64::from(min_spp) => {
            Ok(format!("{} ({s} spp, seed {}, max_depth {max_depth})", exr.display(), opt(get("seed"))))
        }
        _ => Err(format!("{} has {} spp, fewer than {min_spp}", exr.display(), opt(spp))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reference_fits_by_the_record_beside_it() {
        let d = tempfile::tempdir().unwrap();
        let exr = d.path().join("front.ref.exr");
        let record = d.path().join("front.ref.json");
        let fits = |need| reference_fits(&exr, (64, 48), 3, 64, need);
        assert!(fits(false).unwrap_err().contains("does not exist"));
        std::fs::write(&exr, b"not read here").unwrap();
        assert!(fits(false).unwrap().contains("spp and path length unknown"));
        std::fs::write(&record, b"{ not json").unwrap();
        assert!(fits(true).unwrap_err().contains("no readable"), "a broken record is refused when needed");
        let write = |w: u32, h: u32, depth: i32, spp: u32| {
            let v = serde_json::json!({"width": w, "height": h, "max_depth": depth, "spp": spp, "seed": 1});
            std::fs::write(&record, v.to_string()).unwrap();
        };
        write(64, 48, 3, 1024);
        assert!(fits(true).unwrap().contains("1024 spp"));
        write(48, 64, 3, 1024);
        assert!(fits(true).unwrap_err().contains("is 48x64, not 64x48"));
        write(64, 48, 2, 1024);
        assert!(fits(true).unwrap_err().contains("max_depth 2, not 3"));
        write(64, 48, 3, 63);
        assert!(fits(true).unwrap_err().contains("63 spp, fewer than 64"));
    }

    fn point(method: Method, wall: f64, e: f64) -> Point {
        Point {
            method,
            max_solid_angle: None,
            resolution: None,
            spp: 1,
            seed: 0,
            flags: String::new(),
            wall_s: wall,
            render_s: wall * 0.9,
            errors: Errors { mean_relative: e, rmse: e, relmse: e * e },
            is_default: false,
        }
    }

    fn pbgi() -> Method {
        Method::Pbgi { variant: "pbgi".to_owned() }
    }

    /// A synthetic path tracer: error = 0.5·t^-½ at t = 1, 4, 16, 64.
    fn power_law_curve() -> Curve {
        let pts: Vec<(f64, f64)> = [1.0, 4.0, 16.0, 64.0].iter().map(|&t: &f64| (t, 0.5 * t.powf(-0.5))).collect();
        Curve::new(&pts, -0.5).unwrap()
    }

    #[test]
    fn interpolation_is_exact_on_a_power_law() {
        let c = power_law_curve();
        for t in [1.0, 1.7, 3.0, 4.0, 10.0, 33.3, 64.0] {
            let (got, basis) = c.time_at(0.5 * f64::powf(t, -0.5)).unwrap();
            assert!((got / t - 1.0).abs() < 1e-12, "{t}: {got}");
            assert_eq!(basis, Basis::Interpolated);
        }
    }

    #[test]
    fn extrapolation_follows_the_monte_carlo_law() {
        let c = power_law_curve();
        // Below the lowest error (longer than the longest run) and above the highest.
        for (t, basis) in [(1000.0, Basis::Extrapolated), (0.01, Basis::Extrapolated)] {
            let (got, b) = c.time_at(0.5 * f64::powf(t, -0.5)).unwrap();
            assert!((got / t - 1.0).abs() < 1e-12, "{t}: {got}");
            assert_eq!(b, basis);
        }
        // relMSE ∝ 1/t: a hundredth of the error takes a hundred times longer.
        let c = Curve::new(&[(2.0, 1e-3)], -1.0).unwrap();
        let (t, _) = c.time_at(1e-5).unwrap();
        assert!((t - 200.0).abs() < 1e-9);
    }

    #[test]
    fn a_flattened_curve_uses_its_first_crossing_and_lowest_point() {
        // Errors stop falling at the end (the reference's own noise).
        let c = Curve::new(&[(1.0, 0.4), (4.0, 0.2), (16.0, 0.1), (64.0, 0.11)], -0.5).unwrap();
        let (t, b) = c.time_at(0.15).unwrap();
        assert_eq!(b, Basis::Interpolated);
        assert!(t > 4.0 && t < 16.0);
        // Below everything: from the lowest-error point (16 s, 0.1), not the last one.
        let (t, b) = c.time_at(0.05).unwrap();
        assert_eq!(b, Basis::Extrapolated);
        assert!((t - 64.0).abs() < 1e-9);
    }

    #[test]
    fn unusable_points_are_dropped() {
        assert!(Curve::new(&[(0.0, 0.1), (f64::NAN, 0.1), (1.0, 0.0)], -0.5).is_none());
        assert!(Curve::new(&[(1.0, 0.1)], 0.5).is_none());
        assert!(power_law_curve().time_at(0.0).is_none());
        assert!(power_law_curve().time_at(f64::NAN).is_none());
    }

    #[test]
    fn power_law_fit_recovers_exponent_and_prefactor() {
        let pts: Vec<(f64, f64)> = [0.5, 2.0, 9.0, 40.0].iter().map(|&t: &f64| (t, 3.0 * t.powf(-0.7))).collect();
        let (p, a) = fit_power_law(&pts).unwrap();
        assert!((p + 0.7).abs() < 1e-12 && (a - 3.0).abs() < 1e-12);
        assert!(fit_power_law(&[(1.0, 1.0)]).is_none());
        assert!(fit_power_law(&[(1.0, 1.0), (1.0, 2.0)]).is_none());
    }

    fn sample_points() -> Vec<Point> {
        let mut v: Vec<Point> = [1.0, 4.0, 16.0, 64.0]
            .iter()
            .enumerate()
            .map(|(i, &t): (usize, &f64)| {
                let mut p = point(Method::PathTracer, t, 0.5 * t.powf(-0.5));
                p.spp = 1 << (2 * i);
                p
            })
            .collect();
        let mut a = point(pbgi(), 2.0, 0.0625); // the path tracer needs 64 s: 32×
        a.max_solid_angle = Some(0.1);
        a.resolution = Some(16);
        a.is_default = true;
        let mut b = point(pbgi(), 1.0, 0.125); // 16 s: 16×
        b.max_solid_angle = Some(0.4);
        b.resolution = Some(8);
        v.insert(2, a);
        v.push(b);
        v
    }

    #[test]
    fn speed_ups_best_and_default() {
        let pts = sample_points();
        let a = analyse(&pts, Metric::MeanRelative);
        let best = a.pt.best().unwrap();
        assert_eq!(pts[best].max_solid_angle, Some(0.1));
        let s = a.pt.wall[best].unwrap();
        assert!((s.factor - 32.0).abs() < 1e-9 && (s.baseline_time - 64.0).abs() < 1e-9);
        assert_eq!(a.default_point(&pts), Some(best));
        let b = pts.iter().position(|p| p.max_solid_angle == Some(0.4)).unwrap();
        assert!((a.pt.wall[b].unwrap().factor - 16.0).abs() < 1e-9);
        // The render clock scales both sides by 0.9: the same factors.
        assert!((a.pt.render[b].unwrap().factor - 16.0).abs() < 1e-9);
        assert!(a.pt.wall.iter().zip(&pts).all(|(s, p)| s.is_some() == p.is_pbgi()));
        assert!((a.pt.exponent.unwrap() + 0.5).abs() < 1e-12);
        // No Mitsuba points: no Mitsuba speed-ups, and the report does not show it.
        assert!(!a.mitsuba.measured && a.mitsuba.wall.iter().all(Option::is_none));
        assert_eq!(a.shown().len(), 1);
        let summary = a.summary(&pts).join("\n");
        assert!(summary.contains("best (pbgi, σ 0.100 sr, R 16, 1 spp): 32.0×"), "{summary}");
        assert_eq!(settings(&pts[0]), "path-tracer, 1 spp");
        // relMSE = e²: the same times, so the same speed-ups.
        let r = analyse(&pts, Metric::Relmse);
        assert!((r.pt.wall[b].unwrap().factor - 16.0).abs() < 1e-6);
    }

    #[test]
    fn no_path_tracer_means_no_speed_up() {
        let pts: Vec<Point> = sample_points().into_iter().filter(|p| p.is_pbgi()).collect();
        let a = analyse(&pts, Metric::Rmse);
        assert!(a.pt.best().is_none() && a.pt.wall.iter().all(Option::is_none));
        assert!(a.summary(&pts)[1].contains("no PBGI point"));
    }

    #[test]
    fn csv_has_one_line_per_point_and_quotes() {
        let mut pts = sample_points();
        pts[0].flags = "--x \"a,b\"".to_owned();
        let a = analyse(&pts, Metric::MeanRelative);
        let text = csv(&pts, &a);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), pts.len() + 1);
        let columns = lines[0].split(',').count();
        assert_eq!(columns, 24);
        assert!(lines[2..].iter().all(|l| l.split(',').count() == columns), "{text}");
        assert!(lines[1].contains("\"--x \"\"a,b\"\"\""));
        assert!(lines[3].starts_with("pbgi,pbgi,0.1,16,1,"), "{}", lines[3]);
        assert!(lines[3].contains(",true,mean_relative,64,32,"), "{}", lines[3]);
    }

    #[test]
    fn markdown_is_sorted_and_marks_extrapolation() {
        let mut pts = sample_points();
        pts.push(point(pbgi(), 0.5, 0.01)); // below every path-tracer error
        let a = analyse(&pts, Metric::MeanRelative);
        let md = markdown(&pts, &a, &["Scene: test.".to_owned()]);
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| method")).collect();
        assert_eq!(rows.len(), pts.len());
        assert!(rows[..4].iter().all(|r| r.starts_with("| path-tracer |")));
        let spp: Vec<&str> = rows[..4].iter().map(|r| r.split('|').nth(4).unwrap_or("").trim()).collect();
        assert_eq!(spp, ["1", "4", "16", "64"]);
        let walls: Vec<f64> = rows[4..].iter().map(|r| r.split('|').nth(5).unwrap().trim().parse().unwrap()).collect();
        assert!(walls.windows(2).all(|w| w[0] <= w[1]), "{walls:?}");
        assert!(md.contains("pbgi (default)") && md.contains("×†") && md.contains("Scene: test."));
    }

    #[test]
    fn svg_draws_every_series() {
        let text = svg(&sample_points(), Metric::MeanRelative, "test").unwrap();
        assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
        for label in ["path tracer", "pbgi, R 16", "pbgi, R 8", "default settings", "mean relative error"] {
            assert!(text.contains(label), "{label} missing");
        }
        assert!(svg(&[], Metric::Rmse, "empty").is_err());
    }

    fn mitsuba() -> Method {
        Method::Mitsuba { variant: "llvm_ad_rgb".to_owned() }
    }

    /// sample_points() plus a Mitsuba series four times slower than the path tracer on
    /// the wall clock (error = 0.5·(t/4)^-½ at t = 4 … 256) whose render seconds are half
    /// its wall (start-up).
    fn points_with_mitsuba() -> Vec<Point> {
        let mut pts = sample_points();
        for (i, t) in [256.0, 4.0, 64.0, 16.0].into_iter().enumerate() {
            let mut p = point(mitsuba(), t, 0.5 * f64::powf(t / 4.0, -0.5));
            p.render_s = 0.5 * t;
            p.spp = [64, 1, 16, 4][i];
            pts.insert(2 * i, p);
        }
        pts
    }

    #[test]
    fn mitsuba_is_a_second_baseline() {
        let pts = points_with_mitsuba();
        let a = analyse(&pts, Metric::MeanRelative);
        // Mitsuba's points leave the path tracer's comparison as it was.
        let without = analyse(&sample_points(), Metric::MeanRelative);
        let pbgi_speed_ups = |c: &Comparison| -> Vec<Option<SpeedUp>> {
            c.wall.iter().zip(&pts).filter(|(_, p)| p.is_pbgi()).map(|(s, _)| *s).collect()
        };
        assert_eq!(pbgi_speed_ups(&a.pt), without.pt.wall.iter().copied().flatten().map(Some).collect::<Vec<_>>());
        // σ 0.1 (error 0.0625, 2 s wall, 1.8 s render): Mitsuba needs 256 s wall (128×),
        // 128 s render (71.1×).
        let best = a.mitsuba.best().unwrap();
        assert_eq!(pts[best].max_solid_angle, Some(0.1));
        let (w, r) = (a.mitsuba.wall[best].unwrap(), a.mitsuba.render[best].unwrap());
        assert!((w.baseline_time - 256.0).abs() < 1e-9 && (w.factor - 128.0).abs() < 1e-9, "{w:?}");
        assert!((r.baseline_time - 128.0).abs() < 1e-9 && (r.factor - 128.0 / 1.8).abs() < 1e-9, "{r:?}");
        assert_eq!(w.basis, Basis::Interpolated);
        // σ 0.4 (error 0.125): 64 s, between Mitsuba's 16 and 64 spp.
        let b = pts.iter().position(|p| p.max_solid_angle == Some(0.4)).unwrap();
        assert!((a.mitsuba.wall[b].unwrap().factor - 64.0).abs() < 1e-9);
        assert!(a.mitsuba.wall.iter().zip(&pts).all(|(s, p)| s.is_some() == p.is_pbgi()));
        assert!(a.mitsuba.measured && (a.mitsuba.exponent.unwrap() + 0.5).abs() < 1e-12);

        let summary = a.summary(&pts).join("\n");
        assert!(summary.contains("Equal-error speed-up of PBGI over path tracing (mean relative error):"), "{summary}");
        assert!(summary.contains("over Mitsuba 3 (llvm_ad_rgb; mean relative error):"), "{summary}");
        assert!(
            summary.contains("best (pbgi, σ 0.100 sr, R 16, 1 spp): 128× wall clock (2.00 s against Mitsuba's 256 s")
        );
        assert!(summary.contains("render-only 71.1×"), "{summary}");
        assert_eq!(summary.matches("- default settings (pbgi, σ 0.100 sr").count(), 2, "{summary}");

        let text = csv(&pts, &a);
        let line = text.lines().nth(1 + best).unwrap();
        assert!(line.ends_with(",256,128,128,71.11111111111111,interpolated"), "{line}");
        let m = text.lines().nth(1).unwrap();
        assert!(m.starts_with("mitsuba,llvm_ad_rgb,,,64,") && m.ends_with(",,,,,,,,,,,"), "{m}");
    }

    #[test]
    fn markdown_and_plot_show_mitsuba() {
        let mut pts = points_with_mitsuba();
        pts.push(point(pbgi(), 0.5, 0.01)); // below every baseline's error
        let a = analyse(&pts, Metric::MeanRelative);
        let md = markdown(&pts, &a, &[]);
        let header = md.lines().find(|l| l.starts_with("| method")).unwrap();
        assert!(
            header.contains("| speed-up over PT (wall) |") && header.contains("| speed-up over Mitsuba (render) |")
        );
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| method")).collect();
        assert_eq!(rows.len(), pts.len());
        assert!(md.lines().filter(|l| l.starts_with('|')).all(|l| l.matches('|').count() == 16), "{md}");
        assert!(rows[..4].iter().all(|r| r.starts_with("| path-tracer |")));
        let spp: Vec<&str> = rows[4..8].iter().map(|r| r.split('|').nth(4).unwrap_or("").trim()).collect();
        assert!(rows[4..8].iter().all(|r| r.starts_with("| mitsuba (llvm_ad_rgb) |")), "{md}");
        assert_eq!(spp, ["1", "4", "16", "64"]);
        assert!(rows[4..8].iter().all(|r| r.ends_with("|  |  |  |  |  |  |")), "{md}");
        assert!(md.contains("† beyond the baseline's measured errors"), "{md}");

        let text = svg(&pts, Metric::MeanRelative, "test").unwrap();
        for label in ["path tracer (spp sweep)", "Mitsuba llvm_ad_rgb (spp sweep)", "Mitsuba extrapolated"] {
            assert!(text.contains(label), "{label} missing");
        }
    }

    #[test]
    fn mitsuba_script_output() {
        let log = "2025-01-01 INFO  main  [xml.cpp] Loading scene\n";
        let json = r#"{"variant": "llvm_ad_rgb", "spp": 16, "seed": 3, "seconds": 1.25, "size": [512, 384]}"#;
        let run = parse_mitsuba_run(&format!("{log}{json}\n\n")).unwrap();
        let expected = MitsubaRun {
            variant: "llvm_ad_rgb".to_owned(),
            spp: 16,
            seconds: 1.25,
            size: (512, 384),
            json: json.to_owned(),
        };
        assert_eq!(run, expected);
        for (bad, why) in [
            ("", "no JSON line"),
            ("{not json", "not valid JSON"),
            (r#"{"spp": 16, "seconds": 1, "size": [1, 1]}"#, "no `variant`"),
            (r#"{"variant": "", "spp": 16, "seconds": 1, "size": [1, 1]}"#, "no variant name"),
            (r#"{"variant": "v", "spp": -1, "seconds": 1, "size": [1, 1]}"#, "`spp` is -1"),
            (r#"{"variant": "v", "spp": 1, "seconds": -1, "size": [1, 1]}"#, "`seconds` is not a time"),
            (r#"{"variant": "v", "spp": 1, "seconds": 1, "size": [1]}"#, "`size` is not"),
            (r#"{"variant": "v", "spp": 1, "seconds": 1, "size": [1, 1.5]}"#, "`size` is 1.5"),
        ] {
            let e = format!("{:#}", parse_mitsuba_run(bad).unwrap_err());
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn parsing() {
        assert_eq!(parse_list::<f64>("0.4, 0.2,0.1", "--x").unwrap(), vec![0.4, 0.2, 0.1]);
        assert_eq!(parse_list::<u32>("8,16", "--x").unwrap(), vec![8, 16]);
        assert!(parse_list::<f64>("0.4,-1", "--x").is_err());
        assert!(parse_list::<u32>("", "--x").is_err());
        assert!(parse_list::<u32>("a", "--x").is_err());
        let v = parse_variant("fact:--factorized --cluster-size 8").unwrap();
        assert_eq!(v.label, "fact");
        assert_eq!(v.flags, ["--factorized", "--cluster-size", "8"]);
        assert_eq!(parse_variant("plain:").unwrap().flags, Vec::<String>::new());
        assert!(parse_variant("nolabel").is_err());
        assert!(parse_variant(":--x").is_err());
        assert!(parse_variant("a/b:--x").is_err());
        assert!(parse_variant("x:--resolution 8").is_err());
        assert!(parse_variant("x:--spp=8").is_err());
        assert!(parse_variant("path-tracer:").is_err());
        assert!(parse_variant("mitsuba:--x").is_err());
        assert_eq!("mean-relative".parse::<Metric>().unwrap(), Metric::MeanRelative);
        assert!("psnr".parse::<Metric>().is_err());
    }

    #[test]
    fn interleaving() {
        assert_eq!(interleave(vec![0, 0], vec![1, 2, 3, 4]), [0, 1, 2, 0, 3, 4]);
        assert_eq!(interleave(vec![0, 0, 0], vec![1]), [0, 0, 0, 1]);
        assert_eq!(interleave(vec![], vec![1, 2]), [1, 2]);
        assert_eq!(interleave(vec![0, 0], vec![]), [0, 0]);
        let v = interleave((0..5).map(|i| -i - 1).collect(), (0..16).collect());
        assert_eq!(v.len(), 21);
        assert_eq!(v.iter().filter(|&&x| x >= 0).copied().collect::<Vec<_>>(), (0..16).collect::<Vec<_>>());
        assert_eq!(v.iter().filter(|&&x| x < 0).copied().collect::<Vec<_>>(), [-1, -2, -3, -4, -5]);
    }

    #[test]
    fn log_ticks() {
        assert_eq!(ticks(0.01, 1.0, &[1.0, 5.0]), [0.01, 0.05, 0.1, 0.5, 1.0]);
        assert_eq!(ticks(0.3, 3.0, &[1.0, 2.0]), [1.0, 2.0]);
        assert!(ticks(0.0, 1.0, &[1.0]).is_empty());
        assert_eq!([tick_label(0.05), tick_label(2.0), tick_label(0.1 * 3.0)], ["0.05", "2", "0.3"]);
    }

    #[test]
    fn significant_digits() {
        assert_eq!(sig(0.012345, 3), "0.0123");
        assert_eq!(sig(123.456, 3), "123");
        assert_eq!(sig(1.0, 3), "1.00");
        assert_eq!(sig(0.0, 3), "0");
        assert_eq!(sig(1.5e-7, 2), "1.5e-7");
    }
}
