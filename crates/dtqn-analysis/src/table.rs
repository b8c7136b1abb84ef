//! Tables written as Markdown and LaTeX, and the aggregated CSV behind each figure.

use crate::plot::LineFigure;
use std::path::Path;

/// A table: a header row, then rows grouped under optional section labels.
#[derive(Clone, Debug, Default)]
pub struct Table {
    /// Caption.
    pub caption: String,
    /// Column headers (the first is the row-label column).
    pub columns: Vec<String>,
    /// `(section, cells)`; a new section starts where the label changes.
    pub rows: Vec<(String, Vec<String>)>,
}

fn tex_escape(s: &str) -> String {
    s.replace('\\', "\\textbackslash{}")
        .replace('&', "\\&")
        .replace('%', "\\%")
        .replace('_', "\\_")
        .replace('#', "\\#")
        .replace('±', "$\\pm$")
        .replace('×', "$\\times$")
}

impl Table {
    /// GitHub-flavoured Markdown.
    pub fn markdown(&self) -> String {
        let mut out = format!("{}\n\n", self.caption);
        let with_section = self.rows.iter().any(|(s, _)| !s.is_empty());
        let mut header = self.columns.clone();
        if with_section {
            header.insert(0, String::new());
        }
        out += &format!("| {} |\n", header.join(" | "));
        out += &format!("|{}\n", "---|".repeat(header.len()));
        let mut last = None;
        for (section, cells) in &self.rows {
            let mut row = cells.clone();
            if with_section {
                let label = if last == Some(section) { String::new() } else { section.clone() };
                row.insert(0, label);
                last = Some(section);
            }
            out += &format!("| {} |\n", row.join(" | "));
        }
        out
    }

    /// A LaTeX `table` with `booktabs` rules.
    pub fn latex(&self) -> String {
        let with_section = self.rows.iter().any(|(s, _)| !s.is_empty());
        let ncols = self.columns.len() + usize::from(with_section);
        let spec: String =
            (0..ncols).map(|i| if i < 1 + usize::from(with_section) { 'l' } else { 'r' }).collect();
        let mut out = String::from("\\begin{table}[t]\n\\centering\n");
        out += &format!(
            "\\caption{{{}}}\n\\begin{{tabular}}{{{spec}}}\n\\toprule\n",
            tex_escape(&self.caption)
        );
        let mut header: Vec<String> = self.columns.iter().map(|c| tex_escape(c)).collect();
        if with_section {
            header.insert(0, String::new());
        }
        out += &format!("{} \\\\\n\\midrule\n", header.join(" & "));
        let mut last: Option<&String> = None;
        for (section, cells) in &self.rows {
            let mut row: Vec<String> = cells.iter().map(|c| tex_escape(c)).collect();
            if with_section {
                if last.is_some() && last != Some(section) {
                    out += "\\midrule\n";
                }
                row.insert(
                    0,
                    if last == Some(section) { String::new() } else { tex_escape(section) },
                );
                last = Some(section);
            }
            out += &format!("{} \\\\\n", row.join(" & "));
        }
        out + "\\bottomrule\n\\end{tabular}\n\\end{table}\n"
    }

    /// Writes `stem.md` and `stem.tex`.
    pub fn write(&self, stem: &Path) -> std::io::Result<()> {
        std::fs::write(crate::stem::file(stem, "md"), self.markdown())?;
        std::fs::write(crate::stem::file(stem, "tex"), self.latex())
    }
}

/// One row of a figure's aggregated CSV.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AggRow {
    /// Panel (domain).
    pub panel: String,
    /// Series (network or variant).
    pub series: String,
    /// Evaluation step.
    pub step: u64,
    /// Mean wall-clock hours at that step.
    pub hours: f64,
    /// Mean over seeds.
    pub mean: f64,
    /// Standard error over seeds.
    pub stderr: f64,
    /// Seeds.
    pub seeds: usize,
}

/// Writes the numbers behind `fig` as CSV (one row per panel, series and step).
pub fn write_aggregated_csv(fig: &LineFigure, path: &Path) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_path(path)?;
    for p in &fig.panels {
        for s in &p.series {
            for pt in &s.points {
                w.serialize(AggRow {
                    panel: p.title.clone(),
                    series: s.label.clone(),
                    step: pt.step,
                    hours: pt.hours,
                    mean: pt.mean,
                    stderr: pt.stderr,
                    seeds: pt.n,
                })?;
            }
        }
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_and_latex_show_sections_once() {
        let t = Table {
            caption: "Ablations".into(),
            columns: vec!["variant".into(), "7x7".into()],
            rows: vec![
                ("Structure".into(), vec!["DTQN".into(), "75.2 ± 7.2".into()]),
                ("Structure".into(), vec!["Gate only".into(), "78.3 ± 4.4".into()]),
                ("Positions".into(), vec!["None".into(), "85.5 ± 3.7".into()]),
            ],
        };
        let md = t.markdown();
        assert!(md.contains("| Structure | DTQN | 75.2 ± 7.2 |"), "{md}");
        assert!(md.contains("|  | Gate only |"), "{md}");
        let tex = t.latex();
        assert!(tex.contains("Structure & DTQN & 75.2 $\\pm$ 7.2 \\\\"), "{tex}");
        assert_eq!(tex.matches("\\midrule").count(), 2, "{tex}");
    }
}
