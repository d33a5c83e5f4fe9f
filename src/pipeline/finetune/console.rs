//! What `himap finetune` shows a person: stage lines and an evaluation bar on
//! stderr as it goes, and the comparison as a plain-text table at the end.

use crate::pipeline::finetune::{FinetuneProgress, FinetuneReport};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::Path;

/// Renders progress events on stderr (nothing when `quiet`).
pub struct Console {
    quiet: bool,
    bar: ProgressBar,
}

impl Console {
    pub fn new(quiet: bool) -> Console {
        let bar = ProgressBar::hidden();
        bar.set_style(
            ProgressStyle::with_template("evaluation {bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Console { quiet, bar }
    }

    pub fn is_quiet(&self) -> bool {
        self.quiet
    }

    pub fn show(&mut self, event: FinetuneProgress<'_>) {
        if self.quiet {
            return;
        }
        match event {
            FinetuneProgress::Stage(line) => eprintln!("{line}"),
            FinetuneProgress::Epoch(log) => eprintln!(
                "train: epoch {} val accuracy {:.4} loss {:.4} ({:.0} s)",
                log.epoch,
                log.val_accuracy.unwrap_or(f64::NAN),
                log.val_loss.unwrap_or(f64::NAN),
                log.seconds
            ),
            FinetuneProgress::EvalRun { done, total } => {
                if self.bar.is_hidden() {
                    self.bar.set_draw_target(ProgressDrawTarget::stderr());
                    self.bar.set_length(total as u64);
                }
                self.bar.set_position(done as u64);
            }
        }
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

/// The comparison as a plain-text table, and where the model (`out`) went.
pub fn table(r: &FinetuneReport, out: &Path) -> String {
    let mut text = format!(
        "model {} for map {} ({}x{}, fingerprint {}), from {}\n\
         fine-tuned in {:.1} of {:.0} min: {} instances, {} samples, {} base epochs, {} round(s) ({} samples); evaluation {:.0} s\n\
         held-out scenarios, shielded unless named; sum of costs and makespan over the instances all three got home\n\
         {:>7} {:>9} {:>7} {:>12} {:>12} {:>12} {:>10} {:>10}\n",
        r.model_id,
        r.map.name,
        r.map.width,
        r.map.height,
        r.map.fingerprint,
        r.base_model_id,
        r.spent_minutes,
        r.budget_minutes,
        r.training_instances,
        r.training_samples,
        r.base_epochs,
        r.rounds,
        r.round_samples,
        r.eval_seconds,
        "robots",
        "config",
        "home",
        "SoC",
        "/ pibt",
        "/ bound",
        "makespan",
        "s/run"
    );
    for c in &r.evaluation {
        let pibt = c.get("pibt").map_or(f64::NAN, |f| f.sum_of_costs);
        for f in &c.figures {
            text += &format!(
                "{:>7} {:>9} {:>3}/{:<3} {:>12.1} {:>12.3} {:>12.3} {:>10.1} {:>10.2}\n",
                c.agents,
                f.config,
                f.all_home,
                c.instances,
                f.sum_of_costs,
                f.sum_of_costs / pibt,
                f.sum_of_costs / c.lower_bound,
                f.makespan,
                f.seconds_per_run
            );
        }
    }
    text += &format!("wrote {} (and {})\n", out.display(), out.with_extension("finetune.json").display());
    text
}
