//! `simulate`: plans, simulates and writes every session (in parallel), then `truth.json`.

use crate::csv_out::write_csv;
use crate::error::SimError;
use crate::mcap_out::{write_mcap, McapSession};
use crate::params::TherapistMode;
use crate::params::ValidSimParams;
use crate::physics::simulate_grid;
use crate::profile::{leg_name, severity_strata, DyadProfile, Therapist, LEFT, RIGHT};
use crate::record::{make_ticks, record, FloorSums, Simulated, PATIENT, THERAPIST};
use crate::session::SessionPlan;
use crate::truth::*;
use dyad_formats::corc::civil_from_seconds;
use dyad_formats::{CorcFileName, Role};
use rayon::prelude::*;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Reported after each finished session.
#[derive(Clone, Debug)]
pub struct Progress {
    pub done: usize,
    pub total: usize,
    pub dyad: u32,
    pub session: u32,
}

#[derive(Clone, Debug)]
pub struct Summary {
    pub out_dir: PathBuf,
    pub files: Vec<PathBuf>,
    pub bytes: u64,
    pub patient_rows: u64,
    pub therapist_rows: u64,
    pub heel_strikes: u64,
    pub abnormal_strides: u64,
    pub noise_floor: NoiseFloor,
}

/// What earlier versions named their temporaries; still recognised as ours.
const PARTIAL_PREFIX: &str = ".partial-";

fn is_ours(name: &str) -> bool {
    name == TRUTH_FILE
        || name.starts_with(PARTIAL_PREFIX)
        || dyad_files::is_temporary(name)
        || (name.ends_with(".csv") && CorcFileName::parse(name).is_ok())
        || (name.starts_with("Dyad") && name.contains("_Session") && name.ends_with(".mcap"))
}

/// Makes sure `out` can receive a simulation: new or empty, or (with `overwrite`) holding only
/// files an earlier `dyad simulate` wrote, which are then removed.
fn prepare_out_dir(out: &Path, overwrite: bool) -> Result<(), SimError> {
    if out.exists() && !out.is_dir() {
        return Err(SimError::Io {
            path: out.into(),
            source: std::io::Error::new(std::io::ErrorKind::AlreadyExists, "exists and is not a folder"),
        });
    }
    if out.is_dir() {
        let mut names: Vec<String> = Vec::new();
        for entry in fs::read_dir(out).map_err(SimError::io(out))? {
            let entry = entry.map_err(SimError::io(out))?;
            names.push(entry.file_name().to_string_lossy().into_owned());
        }
        names.sort();
        if let Some(first) = names.first() {
            if !overwrite {
                return Err(SimError::OutputNotEmpty {
                    path: out.into(),
                    example: first.clone(),
                });
            }
            if let Some(foreign) = names.iter().find(|n| !is_ours(n) || !out.join(n).is_file()) {
                return Err(SimError::ForeignFiles {
                    path: out.into(),
                    example: foreign.clone(),
                });
            }
            for n in &names {
                fs::remove_file(out.join(n)).map_err(SimError::io(out.join(n)))?;
            }
        }
    }
    fs::create_dir_all(out).map_err(SimError::io(out))
}

/// Writes through the one crash-safe writer (`dyad_files`), so a complete-looking file is
/// never half-written.
fn write_atomic<T>(
    dir: &Path,
    name: &str,
    write: impl FnOnce(&Path) -> Result<T, SimError>,
) -> Result<(PathBuf, T), SimError> {
    let path = dir.join(name);
    let value = dyad_files::write_with(&path, write, SimError::io(&path))?;
    Ok((path, value))
}

fn rms(sums: &FloorSums) -> NoiseFloor {
    let n = sums.rows.max(1) as f64;
    NoiseFloor {
        rows: sums.rows,
        position_rad: sums.position_sq.map(|s| (s / n).sqrt()),
        velocity_rad_s: sums.velocity_sq.map(|s| (s / n).sqrt()),
    }
}

struct SessionOutput {
    truth: SessionTruth,
    floor: FloorSums,
    files: Vec<(PathBuf, u64)>,
}

fn run_session(
    params: &ValidSimParams,
    profile: &DyadProfile,
    rank: u32,
    session: u32,
    out: &Path,
) -> Result<SessionOutput, SimError> {
    let seed = params.seed;
    let plan = SessionPlan::draw(seed, profile, rank, session, params.minutes);
    let grid = simulate_grid(seed, profile, &plan);
    let ticks = [
        make_ticks(seed, &plan, PATIENT),
        make_ticks(seed, &plan, THERAPIST),
    ];
    let mut floor = FloorSums::default();
    let mut unused = FloorSums::default();
    let sim = Simulated {
        seed,
        profile,
        plan: &plan,
        grid: &grid,
    };
    let rec_p = record(&sim, PATIENT, &ticks[0], &ticks[1], &mut unused);
    let rec_t = record(&sim, THERAPIST, &ticks[1], &ticks[0], &mut floor);
    drop(grid);

    let c = &plan.clocks;
    let name_for = |role: Role, tau0: f64| {
        let (y, mo, d, h, mi, s) = civil_from_seconds(plan.wall_origin_s + tau0.floor() as i64);
        CorcFileName {
            role,
            dyad: plan.dyad,
            date: (y, mo, d),
            time: (h, mi, s),
        }
    };
    let mut files = Vec::new();
    let mut session_files = SessionFiles {
        patient_csv: None,
        therapist_csv: None,
        mcap: None,
    };
    if params.format.csv() {
        for (role, tau0, rec) in [
            (Role::Patient, c.tau_a0, &rec_p),
            (Role::Therapist, c.tau_b0, &rec_t),
        ] {
            let name = name_for(role, tau0).file_name("csv");
            let (path, bytes) = write_atomic(out, &name, |p| write_csv(p, &rec.rows))?;
            files.push((path, bytes));
            match role {
                Role::Patient => session_files.patient_csv = Some(name),
                Role::Therapist => session_files.therapist_csv = Some(name),
            }
        }
    }
    if params.format.mcap() {
        let n = name_for(Role::Patient, c.tau_a0);
        let name = dyad_formats::ros2::mcap_file_name(plan.dyad, session, n.date, n.time);
        let mcap = McapSession {
            dyad: plan.dyad,
            session,
            wall_origin_s: plan.wall_origin_s,
            patient: &rec_p.rows,
            therapist: &rec_t.rows,
        };
        let (path, bytes) = write_atomic(out, &name, |p| write_mcap(p, &mcap))?;
        files.push((path, bytes));
        session_files.mcap = Some(name);
    }

    let a = |tau: f64| micros(c.a_of(tau));
    let b = |tau: f64| micros(c.b_of(tau));
    let in_log = |t: f64| (0.0..=c.log_len_s).contains(&t);
    let mut heel = HeelStrikes::default();
    let mut abnormal = Vec::new();
    for bout in &plan.bouts {
        for leg in [LEFT, RIGHT] {
            let ev = &bout.legs[leg].events;
            let patient_list = if leg == LEFT {
                &mut heel.patient_left_s
            } else {
                &mut heel.patient_right_s
            };
            patient_list.extend(ev.iter().map(|&t| a(t)).filter(|&t| in_log(t)));
            // The therapist's leg mirrored to this patient leg strikes foot_delay later.
            let therapist_list = if leg == LEFT {
                &mut heel.therapist_right_s
            } else {
                &mut heel.therapist_left_s
            };
            therapist_list.extend(
                ev.iter()
                    .map(|&t| b(t + profile.policy.foot_delay_s))
                    .filter(|&t| in_log(t)),
            );
            for (k, m) in bout.legs[leg].mods.iter().enumerate() {
                if let (Some(kind), Some(&end)) = (m.abnormal, ev.get(k + 1)) {
                    abnormal.push(AbnormalTruth {
                        leg: leg_name(leg),
                        kind,
                        start_s: a(ev[k]),
                        end_s: a(end),
                    });
                }
            }
        }
    }
    abnormal.sort_by(|x, y| x.start_s.total_cmp(&y.start_s));
    let count = |role: usize, contact: bool| {
        plan.foot_artifacts[role]
            .iter()
            .flatten()
            .filter(|f| f.contact == contact)
            .count() as u64
    };
    let log_end_tau = |role: usize| {
        if role == PATIENT {
            c.end_a()
        } else {
            c.end_b()
        }
    };
    let blocks = plan
        .blocks
        .iter()
        .enumerate()
        .filter(|(_, bl)| bl.start < log_end_tau(PATIENT).max(log_end_tau(THERAPIST)))
        .map(|(i, bl)| BlockTruth {
            start_patient_s: a(bl.start),
            end_patient_s: a(plan
                .blocks
                .get(i + 1)
                .map_or(c.end_a().max(c.end_b()) + 1.0, |n| n.start)),
            block: bl.clone(),
        })
        .collect();
    let truth = SessionTruth {
        session,
        files: session_files,
        clock: ClockTruth {
            offset_s: c.offset_s(),
            drift_ppm: c.drift * 1e6,
            offset_at_mid_s: c.offset_s() + c.drift * 0.5 * c.log_len_s,
            patient_rate_hz: ticks[0].rate_hz,
            therapist_rate_hz: ticks[1].rate_hz,
            latency_fixed_s: plan.latency_s.0,
            latency_exp_mean_s: plan.latency_s.1,
        },
        rows: RowsTruth {
            patient_written: rec_p.rows.len() as u64,
            patient_duplicated: rec_p.duplicated,
            patient_dropped: rec_p.dropped,
            therapist_written: rec_t.rows.len() as u64,
            therapist_duplicated: rec_t.duplicated,
            therapist_dropped: rec_t.dropped,
        },
        stride_period_s: plan.stride_period_s,
        episodes: plan
            .episodes
            .iter()
            .enumerate()
            .map(|(i, e)| EpisodeTruth {
                episode: i as u32 + 1,
                green_button_patient_s: e.button_on.iter().map(|&(x, y)| [a(x), a(y)]).collect(),
                green_button_therapist_s: e.button_on.iter().map(|&(x, y)| [b(x), b(y)]).collect(),
                walk_start_patient_s: a(e.walk_start),
                walk_stop_patient_s: a(e.walk_stop),
            })
            .collect(),
        blocks,
        heel_strikes: heel,
        abnormal_strides: abnormal,
        foot_sensor_artifacts: ArtifactCounts {
            patient_bounces: count(PATIENT, false),
            patient_spurious_contacts: count(PATIENT, true),
            therapist_bounces: count(THERAPIST, false),
            therapist_spurious_contacts: count(THERAPIST, true),
        },
        noise_floor: rms(&floor),
    };
    Ok(SessionOutput { truth, floor, files })
}

/// The shared therapist (when there is one) and every dyad's profile, in dyad order: what
/// `params` simulates, and what a closed-loop trial of its patients starts from.
pub fn draw_profiles(params: &ValidSimParams) -> (Option<Therapist>, Vec<DyadProfile>) {
    let ids = params.dyad_ids();
    let therapist = match params.therapist {
        TherapistMode::Shared => Some(Therapist::draw(params.seed)),
        TherapistMode::PerDyad => None,
    };
    let profiles = ids
        .iter()
        .zip(severity_strata(params.seed, ids.len()))
        .map(|(&d, stratum)| DyadProfile::draw(params.seed, d, stratum, therapist.as_ref()))
        .collect();
    (therapist, profiles)
}

/// Simulates `params` into `out` (see the crate docs for the model). With `overwrite`, a
/// folder holding a previous simulation is emptied first; any other non-empty folder is
/// refused before anything is written.
pub fn simulate(
    params: &ValidSimParams,
    out: &Path,
    overwrite: bool,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Summary, SimError> {
    prepare_out_dir(out, overwrite)?;
    let (therapist, profiles) = draw_profiles(params);
    let therapist = TherapistTruth::new(params.therapist, therapist);
    let jobs: Vec<(usize, u32)> = (0..profiles.len())
        .flat_map(|i| (1..=params.sessions).map(move |s| (i, s)))
        .collect();
    let done = AtomicUsize::new(0);
    let results: Vec<Result<SessionOutput, SimError>> = jobs
        .par_iter()
        .map(|&(d, s)| {
            let r = run_session(params, &profiles[d], d as u32, s, out);
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            progress(Progress {
                done: n,
                total: jobs.len(),
                dyad: profiles[d].dyad,
                session: s,
            });
            r
        })
        .collect();
    let mut per_dyad: Vec<Vec<SessionOutput>> = (0..profiles.len()).map(|_| Vec::new()).collect();
    for (r, &(d, _)) in results.into_iter().zip(&jobs) {
        per_dyad[d].push(r?);
    }
    let mut summary = Summary {
        out_dir: out.into(),
        files: Vec::new(),
        bytes: 0,
        patient_rows: 0,
        therapist_rows: 0,
        heel_strikes: 0,
        abnormal_strides: 0,
        noise_floor: NoiseFloor::default(),
    };
    let mut pooled = FloorSums::default();
    let mut dyads = Vec::new();
    for (profile, sessions) in profiles.into_iter().zip(per_dyad) {
        let mut sums = FloorSums::default();
        let mut truths = Vec::new();
        for s in sessions {
            sums.add(&s.floor);
            for (path, bytes) in s.files {
                summary.files.push(path);
                summary.bytes += bytes;
            }
            let t = s.truth;
            summary.patient_rows += t.rows.patient_written;
            summary.therapist_rows += t.rows.therapist_written;
            let hs = &t.heel_strikes;
            summary.heel_strikes += (hs.patient_left_s.len() + hs.patient_right_s.len()) as u64;
            summary.abnormal_strides += t.abnormal_strides.len() as u64;
            truths.push(t);
        }
        pooled.add(&sums);
        dyads.push(DyadTruth {
            profile,
            noise_floor: rms(&sums),
            sessions: truths,
        });
    }
    summary.noise_floor = rms(&pooled);
    let truth = Truth {
        generator: GENERATOR,
        format_version: 1,
        params: params.clone(),
        conventions: CONVENTIONS,
        therapist,
        noise_floor: summary.noise_floor.clone(),
        dyads,
    };
    let (path, bytes) = write_atomic(out, TRUTH_FILE, |p| {
        let text = serde_json::to_vec_pretty(&truth).expect("truth serialises");
        fs::write(p, &text).map_err(SimError::io(p))?;
        Ok(text.len() as u64)
    })?;
    summary.files.push(path);
    summary.bytes += bytes;
    summary.files.sort();
    Ok(summary)
}
