//! A sweep's table (issue 25): one row per combination — its swept values, state, the
//! all-dyads and across-folds rMSE, time — sorted by the chosen metric's mean over the
//! leave-one-out folds, the best marked and tested against each other combination (the paired
//! signed-rank test over the folds, Holm-corrected: [`crate::rank_sweep`]); and per stage, how
//! many of the sweep's jobs ran and how many were cache hits. `dyad sweep` and
//! `GET /api/v1/sweeps/{id}` both render it here.

use crate::sweep_rank::{rank, Candidate};
use crate::wilcoxon::SignedRank;
use crate::StTable;
use serde::Serialize;
use std::collections::BTreeMap;

/// What ranks the combinations: a quantity's mean rMSE over the leave-one-out folds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepMetric {
    #[default]
    Position,
    Velocity,
}

impl std::str::FromStr for SweepMetric {
    type Err = String;

    /// `position` or `velocity`, as a query or a command line names it.
    fn from_str(s: &str) -> Result<SweepMetric, String> {
        match s {
            "position" => Ok(SweepMetric::Position),
            "velocity" => Ok(SweepMetric::Velocity),
            other => Err(format!("{other:?}: use position or velocity")),
        }
    }
}

impl SweepMetric {
    pub fn name(self) -> &'static str {
        match self {
            SweepMetric::Position => "position",
            SweepMetric::Velocity => "velocity",
        }
    }

    fn unit(self) -> &'static str {
        match self {
            SweepMetric::Position => "deg",
            SweepMetric::Velocity => "deg/s",
        }
    }
}

/// One run of the sweep as the store has it.
#[derive(Clone, Debug)]
pub struct SweepRunInput {
    pub run: i64,
    pub state: String,
    /// Swept key → its value in this run, as TOML writes it.
    pub values: BTreeMap<String, String>,
    /// Seconds its executed jobs ran, added up (a cache hit costs none): what this combination
    /// cost beyond what the sweep's other runs had computed.
    pub job_seconds: f64,
    /// `None` while the run has no table.
    pub table: Option<StTable>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepRow {
    /// 1 for the best; in the table's order.
    pub rank: usize,
    pub best: bool,
    pub run: i64,
    pub state: String,
    pub values: BTreeMap<String, String>,
    /// The all-dyads model's mean over the joints.
    pub all_position_deg: Option<f64>,
    pub all_velocity_deg_s: Option<f64>,
    /// Mean and standard deviation over the leave-one-out folds.
    pub loo_position_deg: Option<(f64, f64)>,
    pub loo_velocity_deg_s: Option<(f64, f64)>,
    pub job_seconds: f64,
    /// The metric on each leave-one-out fold (`PT1` → rMSE), which the test pairs.
    pub folds: Vec<(String, f64)>,
    /// This combination against the best (its folds − the best's); `None` for the best and
    /// where there is nothing to test.
    pub wilcoxon: Option<SignedRank>,
    /// The test's p-value after Holm's correction over the comparisons made.
    pub p_holm: Option<f64>,
}

/// How many of the sweep's jobs of a stage ran and how many the cache answered.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SweepStage {
    pub stage: String,
    pub executed: usize,
    pub cached: usize,
    pub other: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepTable {
    pub sweep: i64,
    pub name: String,
    pub mode: String,
    pub keys: Vec<String>,
    pub metric: SweepMetric,
    pub rows: Vec<SweepRow>,
    /// The comparisons Holm's correction is over.
    pub comparisons: usize,
    pub stages: Vec<SweepStage>,
}

/// The table's header: what the sweep is.
pub struct SweepHead {
    pub sweep: i64,
    pub name: String,
    pub mode: String,
    pub keys: Vec<String>,
}

impl SweepTable {
    pub fn new(
        head: SweepHead,
        metric: SweepMetric,
        runs: Vec<SweepRunInput>,
        stages: Vec<SweepStage>,
    ) -> Self {
        let candidates: Vec<Candidate> = runs
            .iter()
            .map(|r| Candidate {
                folds: r.table.as_ref().map_or_else(Vec::new, |t| folds(t, metric)),
            })
            .collect();
        let ranked = rank(&candidates);
        let comparisons = ranked.iter().filter(|r| r.p_holm.is_some()).count();
        let rows = ranked
            .into_iter()
            .enumerate()
            .map(|(place, r)| {
                let run = &runs[r.index];
                let all = run
                    .table
                    .as_ref()
                    .and_then(|t| t.rows.iter().find(|row| row.fold == "all"));
                SweepRow {
                    rank: place + 1,
                    best: r.best,
                    run: run.run,
                    state: run.state.clone(),
                    values: run.values.clone(),
                    all_position_deg: all.map(|a| a.position_mean),
                    all_velocity_deg_s: all.map(|a| a.velocity_mean),
                    loo_position_deg: run.table.as_ref().and_then(|t| t.loo_position),
                    loo_velocity_deg_s: run.table.as_ref().and_then(|t| t.loo_velocity),
                    job_seconds: run.job_seconds,
                    folds: candidates[r.index].folds.clone(),
                    wilcoxon: r.test,
                    p_holm: r.p_holm,
                }
            })
            .collect();
        SweepTable {
            sweep: head.sweep,
            name: head.name,
            mode: head.mode,
            keys: head.keys,
            metric,
            rows,
            comparisons,
            stages,
        }
    }

    pub fn markdown(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
        let pm = |v: Option<(f64, f64)>| v.map_or("–".to_string(), |(m, s)| format!("{m:.2} ± {s:.2}"));
        let p = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.4}"));
        let mut s = format!(
            "Sweep {} of {}: {} runs ({} over {}), ranked by the {} rMSE's mean over the leave-one-out folds (lower is better)\n\n",
            self.sweep,
            self.name,
            self.rows.len(),
            self.mode,
            self.keys.join(", "),
            self.metric.name(),
        );
        s += "| rank | run |";
        for k in &self.keys {
            s += &format!(" {k} |");
        }
        s += " state | all position (deg) | all velocity (deg/s) | LOO position (deg) | LOO velocity (deg/s) | job time (s) | W | p | p (Holm) |\n|---|---|";
        s += &"---|".repeat(self.keys.len() + 9);
        s += "\n";
        for r in &self.rows {
            let rank = if r.best {
                format!("{} best", r.rank)
            } else {
                r.rank.to_string()
            };
            s += &format!("| {rank} | {} |", r.run);
            for k in &self.keys {
                s += &format!(" {} |", r.values.get(k).map_or("–", String::as_str));
            }
            s += &format!(
                " {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                r.state,
                opt(r.all_position_deg),
                opt(r.all_velocity_deg_s),
                pm(r.loo_position_deg),
                pm(r.loo_velocity_deg_s),
                r.job_seconds.round(),
                r.wilcoxon
                    .as_ref()
                    .map_or("–".to_string(), |w| format!("{}", w.statistic)),
                p(r.wilcoxon.as_ref().map(|w| w.p_value)),
                p(r.p_holm),
            );
        }
        s += &format!(
            "\nW and p: the Wilcoxon signed-rank test of each combination's {} rMSE ({}) against the best's, \
             paired over the leave-one-out folds both have; p (Holm): corrected over the {} comparisons.\n",
            self.metric.name(),
            self.metric.unit(),
            self.comparisons,
        );
        s += "Job time: the seconds a run's own jobs ran, added up (a cache hit costs none).\n";
        if !self.stages.is_empty() {
            s += "\n| stage | executed | cache hits | not run |\n|---|---|---|---|\n";
            for st in &self.stages {
                s += &format!(
                    "| {} | {} | {} | {} |\n",
                    st.stage, st.executed, st.cached, st.other
                );
            }
        }
        s
    }

    pub fn csv(&self) -> String {
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
        let mut s = String::from("rank,best,run,state");
        for k in &self.keys {
            s += &format!(",{}", csv_field(k));
        }
        s += ",all_position_deg,all_velocity_deg_s,loo_position_mean_deg,loo_position_std_deg,\
              loo_velocity_mean_deg_s,loo_velocity_std_deg_s,job_seconds,wilcoxon_n,wilcoxon_statistic,p_value,p_holm\n";
        for r in &self.rows {
            s += &format!("{},{},{},{}", r.rank, r.best, r.run, r.state);
            for k in &self.keys {
                s += &format!(",{}", csv_field(r.values.get(k).map_or("", String::as_str)));
            }
            let w = r.wilcoxon.as_ref();
            let cells = [
                opt(r.all_position_deg),
                opt(r.all_velocity_deg_s),
                opt(r.loo_position_deg.map(|v| v.0)),
                opt(r.loo_position_deg.map(|v| v.1)),
                opt(r.loo_velocity_deg_s.map(|v| v.0)),
                opt(r.loo_velocity_deg_s.map(|v| v.1)),
                r.job_seconds.to_string(),
                w.map_or(String::new(), |w| w.n.to_string()),
                opt(w.map(|w| w.statistic)),
                opt(w.map(|w| w.p_value)),
                opt(r.p_holm),
            ];
            s += &format!(",{}\n", cells.join(","));
        }
        s
    }

    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a sweep table always serializes")
    }
}

/// The metric on each leave-one-out fold of a run's table.
fn folds(t: &StTable, metric: SweepMetric) -> Vec<(String, f64)> {
    t.rows
        .iter()
        .filter(|r| r.fold.starts_with("PT"))
        .map(|r| {
            let v = match metric {
                SweepMetric::Position => r.position_mean,
                SweepMetric::Velocity => r.velocity_mean,
            };
            (r.fold.clone(), v)
        })
        .collect()
}

/// A CSV field, quoted when it holds a comma, a quote or a line break (a swept string value).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TableRow;

    fn row(fold: &str, position: f64) -> TableRow {
        TableRow {
            fold: fold.into(),
            position_deg: vec![position; 4],
            velocity_deg_s: vec![10.0 * position; 4],
            position_mean: position,
            position_std: 0.0,
            velocity_mean: 10.0 * position,
            velocity_std: 0.0,
            position_floor_ratio: None,
            velocity_floor_ratio: None,
        }
    }

    fn run(id: i64, lr: &str, positions: &[f64]) -> SweepRunInput {
        let mut rows = vec![row("all", 1.0)];
        rows.extend(
            positions
                .iter()
                .enumerate()
                .map(|(k, p)| row(&format!("PT{}", k + 1), *p)),
        );
        let mean = positions.iter().sum::<f64>() / positions.len() as f64;
        SweepRunInput {
            run: id,
            state: "succeeded".into(),
            values: BTreeMap::from([("lstm.learning_rate".to_string(), lr.to_string())]),
            job_seconds: 60.0,
            table: Some(StTable {
                rows,
                loo_position: Some((mean, 0.1)),
                loo_velocity: Some((10.0 * mean, 1.0)),
                noise_floor_position_deg: None,
                noise_floor_velocity_deg_s: None,
                baselines: vec![],
                row_bands: vec![],
                calibrated: vec![],
                calibrated_baselines: vec![],
                identity: vec![],
            }),
        }
    }

    fn table(runs: Vec<SweepRunInput>) -> SweepTable {
        let head = SweepHead {
            sweep: 3,
            name: "quick".into(),
            mode: "grid".into(),
            keys: vec!["lstm.learning_rate".into()],
        };
        SweepTable::new(head, SweepMetric::Position, runs, vec![])
    }

    #[test]
    fn rows_are_ranked_the_best_first_and_every_format_says_so() {
        let mut unfinished = run(9, "0.1", &[]);
        unfinished.table = None;
        unfinished.state = "running".into();
        let t = table(vec![
            run(7, "0.001", &[3.0, 3.2, 3.4, 3.1, 3.3, 3.5]),
            unfinished,
            run(8, "0.003", &[2.0, 2.1, 2.5, 2.2, 2.4, 2.3]),
        ]);
        let order: Vec<i64> = t.rows.iter().map(|r| r.run).collect();
        assert_eq!(
            order,
            [8, 7, 9],
            "the lowest mean first; a run without a table last"
        );
        assert!(t.rows[0].best && t.rows[0].wilcoxon.is_none());
        let w = t.rows[1].wilcoxon.as_ref().unwrap();
        assert_eq!((w.n, w.statistic), (6, 0.0), "7 is worse on every fold");
        assert_eq!(t.comparisons, 1);
        assert_eq!(
            t.rows[1].p_holm,
            Some(w.p_value),
            "one comparison: Holm changes nothing"
        );
        assert!(t.rows[2].wilcoxon.is_none() && t.rows[2].p_holm.is_none());
        let md = t.markdown();
        assert!(md.contains("| 1 best | 8 | 0.003 | succeeded |"), "{md}");
        assert!(md.contains("| 3 | 9 | 0.1 | running | – |"), "{md}");
        let csv = t.csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 4, "{csv}");
        assert!(
            lines[0].starts_with("rank,best,run,state,lstm.learning_rate,all_position_deg"),
            "{csv}"
        );
        assert!(lines[1].starts_with("1,true,8,succeeded,0.003,1,"), "{csv}");
        let json: serde_json::Value = serde_json::from_str(&t.json()).unwrap();
        assert_eq!(json["rows"][1]["folds"][0], serde_json::json!(["PT1", 3.0]));
        assert_eq!(json["metric"], "position");
    }

    #[test]
    fn a_string_value_with_a_comma_is_quoted_in_csv() {
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_field("0.003"), "0.003");
    }
}
