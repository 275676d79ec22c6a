//! `astra report`: the tables of a folder of evaluation results.

use std::path::PathBuf;

use astra_mpc::scenarios::report::Report;
use clap::Args;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A folder of `astra eval --json` results (each `*.json` a row, named by its stem; other
    /// JSON files are skipped), e.g. scenarios/results/.
    dir: PathBuf,
    /// Print the tables as JSON instead of Markdown.
    #[arg(long)]
    json: bool,
    /// Also draw the by-split table as a grouped bar chart (a bar per row, its 95% interval
    /// as a whisker) into this PNG.
    #[cfg(feature = "policy")]
    #[arg(long, value_name = "FILE")]
    png: Option<PathBuf>,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let report = Report::from_dir(&args.dir)?;
    #[cfg(feature = "policy")]
    if let Some(png) = &args.png {
        astra_mpc::policy::plot::write_bars(png, &report.bars())?;
    }
    let text = if args.json {
        format!("{}\n", report.json())
    } else {
        let mut t = report.markdown();
        if !report.skipped.is_empty() {
            t.push_str(&format!(
                "\n(skipped, not evaluation results: {})\n",
                report
                    .skipped
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        t
    };
    Ok(super::emit(&text)?)
}
