//! The bird's-eye picture of a trial: field, CZ, start points, paths.

use crate::{Error, Result};
use corral_sim::headless::TrialSummary;
use corral_sim::{TrialCondition, WorldParams};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

const HERDER_COLOURS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];
const TARGET_COLOUR: RGBColor = RGBColor(44, 160, 44);

/// Draws the paths in `tick_csv` (the `corral simulate` per-tick CSV) into an SVG.
pub fn write_birdseye_svg(
    path: &Path,
    cond: &TrialCondition,
    summary: &TrialSummary,
    tick_csv: &str,
    params: &WorldParams,
) -> Result<()> {
    // Drawing fails only when the SVG cannot be written.
    let failed = |e: DrawingAreaErrorKind<std::io::Error>| Error::format(format_args!("cannot write {}", path.display()), e);
    // agent -> path
    let mut paths: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for line in tick_csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if let (Some(agent), Some(x), Some(y)) = (f.get(2), f.get(4), f.get(5))
            && let (Ok(x), Ok(y)) = (x.parse(), y.parse())
        {
            paths.entry(agent.to_string()).or_default().push((x, y));
        }
    }
    let (hw, hd) = (params.half_width, params.half_depth);
    let root = SVGBackend::new(path, (960, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(failed)?;
    let title = format!(
        "trial {}: {} herders, {} targets, {:?} in {:.1} s ({})",
        summary.trial_id,
        summary.n_herders,
        summary.n_targets,
        summary.outcome,
        summary.duration_s,
        summary.policies.join(", ")
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-hw..hw, -hd..hd)
        .map_err(failed)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").light_line_style(WHITE.mix(0.0)).draw().map_err(failed)?;
    chart
        .draw_series(std::iter::once(Rectangle::new([(-hw, -hd), (hw, hd)], RGBColor(230, 240, 220).filled())))
        .map_err(failed)?;
    let cz: Vec<(f64, f64)> = (0..=72)
        .map(|i| {
            let a = i as f64 / 72.0 * std::f64::consts::TAU;
            (params.cz_radius * a.sin(), params.cz_radius * a.cos())
        })
        .collect();
    chart.draw_series(std::iter::once(Polygon::new(cz, RED.mix(0.35).filled()))).map_err(failed)?;
    for (agent, pts) in &paths {
        let (colour, width) = match agent.strip_prefix('h').and_then(|i| i.parse::<usize>().ok()) {
            Some(i) => (HERDER_COLOURS[i % HERDER_COLOURS.len()], 2),
            None => (TARGET_COLOUR, 2),
        };
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(width)))
            .map_err(failed)?
            .label(agent.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(3)));
        if let Some(&end) = pts.last() {
            chart.draw_series(std::iter::once(Cross::new(end, 5, colour.stroke_width(2)))).map_err(failed)?;
        }
    }
    for (i, h) in cond.herders.iter().enumerate() {
        let c = HERDER_COLOURS[i % HERDER_COLOURS.len()];
        chart.draw_series(std::iter::once(Circle::new((h.pos.x, h.pos.y), 6, c.filled()))).map_err(failed)?;
    }
    for t in &cond.targets {
        chart.draw_series(std::iter::once(Circle::new((t.x, t.y), 6, TARGET_COLOUR.filled()))).map_err(failed)?;
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(failed)?;
    root.present().map_err(failed)?;
    Ok(())
}
