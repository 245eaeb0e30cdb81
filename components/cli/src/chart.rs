//! `parta eval chart`: one SVG bar chart of success per method and category, from the JSON
//! files `parta eval --method ... --json` writes (their `method` and `rows`), with each bar's
//! Wilson 95 % interval.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use serde_json::Value;

/// `parta eval chart`.
#[derive(Debug, clap::Args)]
pub struct ChartArgs {
    /// Result files of `parta eval --method ... --json` (one per method, in legend order),
    /// each as `FILE` or `FILE=LABEL` (the label replaces the method's name, e.g. for a run
    /// with `--set` overrides).
    #[arg(required = true)]
    pub results: Vec<String>,
    /// The split whose rows are drawn.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Output SVG.
    #[arg(long, default_value = "results.svg")]
    pub out: PathBuf,
}

/// One bar: a method's rate and interval in one group.
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    /// Method name.
    pub method: String,
    /// Category (or `all`).
    pub group: String,
    /// Success rate in [0, 1].
    pub rate: f64,
    /// Wilson 95 % interval.
    pub interval: [f64; 2],
    /// Episodes behind it.
    pub episodes: u64,
}

/// The bars of one result document for `split` (category rows and `all`; not the per-class
/// rows).
pub fn bars(doc: &Value, split: &str) -> Vec<Bar> {
    let method = doc["method"].as_str().unwrap_or("?").to_owned();
    doc["rows"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|r| r["split"] == split)
        // The expert's rows name the category `category`; the learned methods' `group`.
        .filter_map(|r| {
            let group = r["group"].as_str().or(r["category"].as_str())?;
            (!group.starts_with("task:")).then(|| Bar {
                method: method.clone(),
                group: group.to_owned(),
                rate: r["rate"].as_f64().unwrap_or(0.0),
                interval: [
                    r["interval"][0].as_f64().unwrap_or(0.0),
                    r["interval"][1].as_f64().unwrap_or(1.0),
                ],
                episodes: r["episodes"].as_u64().unwrap_or(0),
            })
        })
        .collect()
}

const COLOURS: [&str; 8] = [
    "#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#9c755f",
];

/// The chart as SVG: groups (categories, then `all`) along x, one bar per method.
pub fn svg(bars: &[Bar], title: &str) -> String {
    let mut methods: Vec<&str> = Vec::new();
    let mut groups: Vec<&str> = Vec::new();
    for b in bars {
        if !methods.contains(&b.method.as_str()) {
            methods.push(&b.method);
        }
        if !groups.contains(&b.group.as_str()) {
            groups.push(&b.group);
        }
    }
    let (left, top, plot_h, bar_w, gap) = (60.0, 50.0, 300.0, 14.0, 18.0);
    let group_w = bar_w * methods.len() as f64 + gap;
    let width = left + group_w * groups.len() as f64 + 180.0;
    let height = top + plot_h + 90.0;
    let y = |rate: f64| top + plot_h * (1.0 - rate.clamp(0.0, 1.0));
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{height:.0}\" \
         font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" \
         fill=\"white\"/>\n<text x=\"{left}\" y=\"24\" font-size=\"14\">{title}</text>\n"
    );
    for k in 0..=4 {
        let r = k as f64 / 4.0;
        s += &format!(
            "<line x1=\"{left}\" x2=\"{:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{:.0} %</text>\n",
            left + group_w * groups.len() as f64,
            y(r),
            y(r),
            left - 6.0,
            y(r) + 4.0,
            100.0 * r
        );
    }
    for (g, group) in groups.iter().enumerate() {
        let x0 = left + gap / 2.0 + g as f64 * group_w;
        for (m, method) in methods.iter().enumerate() {
            let Some(b) = bars
                .iter()
                .find(|b| b.group == *group && b.method == *method)
            else {
                continue;
            };
            let x = x0 + m as f64 * bar_w;
            let colour = COLOURS[m % COLOURS.len()];
            s += &format!(
                "<rect class=\"bar\" data-method=\"{method}\" data-group=\"{group}\" x=\"{x:.1}\" \
                 y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{colour}\"><title>{method} \
                 {group}: {:.1} % of {}</title></rect>\n\
                 <line x1=\"{:.1}\" x2=\"{:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"black\"/>\n",
                y(b.rate),
                bar_w - 2.0,
                plot_h * b.rate.clamp(0.0, 1.0),
                100.0 * b.rate,
                b.episodes,
                x + bar_w / 2.0 - 1.0,
                x + bar_w / 2.0 - 1.0,
                y(b.interval[0]),
                y(b.interval[1]),
            );
        }
        s += &format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" transform=\"rotate(-35 {:.1} \
             {:.1})\">{group}</text>\n",
            x0 + group_w / 2.0,
            top + plot_h + 16.0,
            x0 + group_w / 2.0,
            top + plot_h + 16.0
        );
    }
    let lx = left + group_w * groups.len() as f64 + 20.0;
    for (m, method) in methods.iter().enumerate() {
        let ly = top + 18.0 * m as f64;
        s += &format!(
            "<rect x=\"{lx:.1}\" y=\"{ly:.1}\" width=\"12\" height=\"12\" fill=\"{}\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\">{method}</text>\n",
            COLOURS[m % COLOURS.len()],
            lx + 18.0,
            ly + 10.0
        );
    }
    s + "</svg>\n"
}

/// Runs `parta eval chart`.
pub fn run(args: ChartArgs) -> Result<ExitCode> {
    let mut all = Vec::new();
    for arg in &args.results {
        let (path, label) = match arg.rsplit_once('=') {
            Some((path, label)) => (PathBuf::from(path), Some(label)),
            None => (PathBuf::from(arg), None),
        };
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let doc: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let mut bars = bars(&doc, &args.split);
        if let Some(label) = label {
            bars.iter_mut().for_each(|b| b.method = label.to_owned());
        }
        if bars.is_empty() {
            bail!(
                "{}: no rows of split {:?} (a `parta eval --method ... --json` file?)",
                path.display(),
                args.split
            );
        }
        all.extend(bars);
    }
    let title = format!(
        "Success (door or drawer open by half its range at the end), {} split, 95 % intervals",
        args.split
    );
    std::fs::write(&args.out, svg(&all, &title))
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc(method: &str, rates: &[(&str, f64)]) -> Value {
        let rows: Vec<Value> = rates
            .iter()
            .map(|(g, r)| {
                serde_json::json!({"split": "test", "group": g, "rate": r,
                    "interval": [r * 0.5, (r * 1.5).min(1.0)], "episodes": 10})
            })
            .chain([serde_json::json!({"split": "train", "group": "all", "rate": 0.9})])
            .chain([serde_json::json!({"split": "test", "group": "task: door", "rate": 0.9})])
            .collect();
        serde_json::json!({"method": method, "rows": rows})
    }

    #[test]
    fn bars_take_the_splits_category_rows_and_the_expert_layout_too() {
        let b = bars(&doc("ours", &[("safe", 0.25), ("all", 0.5)]), "test");
        assert_eq!(b.len(), 2, "train and per-class rows are left out: {b:?}");
        assert_eq!(b[0].group, "safe");
        assert_eq!(b[0].interval, [0.125, 0.375]);
        let expert = serde_json::json!({"method": "scripted-expert", "rows": [
            {"split": "test", "category": "oven", "rate": 1.0, "interval": [0.9, 1.0], "episodes": 31}]});
        assert_eq!(bars(&expert, "test")[0].group, "oven");
    }

    #[test]
    fn svg_draws_one_bar_per_method_and_group_scaled_to_its_rate() {
        let mut b = bars(&doc("ours", &[("safe", 0.25), ("all", 0.5)]), "test");
        b.extend(bars(&doc("random", &[("safe", 1.0), ("all", 0.0)]), "test"));
        let s = svg(&b, "t");
        assert_eq!(s.matches("class=\"bar\"").count(), 4);
        // Plot height 300: a rate of 0.25 is 75 high, 1.0 the full 300.
        assert!(
            s.contains("data-method=\"ours\" data-group=\"safe\"") && s.contains("height=\"75.0\"")
        );
        assert!(s.contains("height=\"300.0\""));
        assert!(s.contains(">random</text>") && s.contains(">safe</text>"));
    }
}
