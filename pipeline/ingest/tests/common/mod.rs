//! Small hand-made raw logs for the crate's folder tests: CORC CSVs and session MCAPs a sync
//! can align (partner stamps both ways, greenButton held), and a way to compare folders byte
//! for byte.
#![allow(dead_code)]

use dyad_formats::ros2::{self, JointState};
use dyad_formats::Role;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Therapist clock minus patient clock, s.
pub const OFFSET_S: f64 = 100.0;
const DELAY_S: f64 = 0.002;
const DT_S: f64 = 0.003;
pub const ROWS: usize = 3000;

/// Time, joints and partner stamp of row `i` of `role`'s log of dyad `dyad`.
fn sample(dyad: u32, role: Role, i: usize) -> (f64, [f64; 4], [f64; 4], f64) {
    let own = i as f64 * DT_S;
    let phase = dyad as f64 * 0.3 + if role == Role::Patient { 0.0 } else { 0.1 };
    let w = 2.0 * std::f64::consts::PI * 0.5;
    let pos = std::array::from_fn(|k| 0.3 * (w * own + phase + k as f64).sin());
    let vel = std::array::from_fn(|k| 0.3 * w * (w * own + phase + k as f64).cos());
    match role {
        Role::Patient => (own, pos, vel, own + OFFSET_S - DELAY_S),
        Role::Therapist => (OFFSET_S + own, pos, vel, own - DELAY_S),
    }
}

fn corc_name(dyad: u32, role: Role, ext: &str) -> String {
    let (who, exo, sec) = match role {
        Role::Patient => ("Patient", 'A', 19),
        Role::Therapist => ("Therapist", 'B', 20),
    };
    format!("{who}{dyad}_X2_SRA_{exo}_04-03-2024_09-05-{sec}.{ext}")
}

/// A good CORC CSV of `role` in dyad `dyad`, session 1.
pub fn csv(dir: &Path, dyad: u32, role: Role) -> PathBuf {
    csv_of(dir, dyad, role, ROWS)
}

/// [`csv`] with `rows` data rows.
pub fn csv_of(dir: &Path, dyad: u32, role: Role, rows: usize) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let mut text = String::from(
        "time,JointPositions_1,JointPositions_2,JointPositions_3,JointPositions_4,\
         JointVelocities_1,JointVelocities_2,JointVelocities_3,JointVelocities_4,\
         greenButton,TimeInteractionSubscription\n",
    );
    for i in 0..rows {
        let (t, p, v, s) = sample(dyad, role, i);
        text += &format!(
            "{t:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},1,{s:.6}\n",
            p[0], p[1], p[2], p[3], v[0], v[1], v[2], v[3]
        );
    }
    let path = dir.join(corc_name(dyad, role, "csv"));
    std::fs::write(&path, text).unwrap();
    path
}

/// A CORC CSV whose row 10 holds a word where a number belongs.
pub fn corrupt_csv(dir: &Path, dyad: u32, role: Role) -> PathBuf {
    let path = csv(dir, dyad, role);
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let rest = lines[10].split_once(',').unwrap().1.to_string();
    lines[10] = format!("oops,{rest}");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    path
}

/// A session MCAP (`Dyad{dyad}_Session1_...mcap`) with the joint states of `robots`, with or
/// without the summary section a recorder writes at the end. `declared` robots get a
/// joint_states channel but no messages.
pub fn session_mcap(dir: &Path, dyad: u32, robots: &[Role], declared: &[Role], summary: bool) -> PathBuf {
    session_mcap_of(dir, dyad, robots, declared, summary, ROWS)
}

/// [`session_mcap`] with `rows` messages per robot.
pub fn session_mcap_of(
    dir: &Path,
    dyad: u32,
    robots: &[Role],
    declared: &[Role],
    summary: bool,
    rows: usize,
) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(ros2::mcap_file_name(dyad, 1, (2024, 3, 4), (9, 5, 19)));
    let mut opts = mcap::WriteOptions::new().profile(ros2::PROFILE).compression(None);
    if !summary {
        opts = opts
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .emit_statistics(false)
            .emit_chunk_indexes(false)
            .emit_message_indexes(false)
            .emit_attachment_indexes(false)
            .emit_metadata_indexes(false);
    }
    let mut w = opts
        .create(std::io::BufWriter::new(std::fs::File::create(&path).unwrap()))
        .unwrap();
    let js = w
        .add_schema(
            ros2::JOINT_STATE_TYPE,
            ros2::SCHEMA_ENCODING,
            ros2::joint_state_schema().as_bytes(),
        )
        .unwrap();
    let mut channels = BTreeMap::new();
    for &role in robots.iter().chain(declared) {
        let topic = ros2::joint_states_topic(&role.robot_namespace());
        let id = w
            .add_channel(js, &topic, ros2::MESSAGE_ENCODING, &BTreeMap::new())
            .unwrap();
        channels.insert(role, id);
    }
    for i in 0..rows {
        for &role in robots {
            let (t, position, velocity, _) = sample(dyad, role, i);
            let micros = (t * 1e6).round() as i64;
            let data = JointState {
                stamp: ros2::stamp_from_micros(micros),
                position,
                velocity,
                effort: [0.0; 4],
            }
            .encode();
            let header = mcap::records::MessageHeader {
                channel_id: channels[&role],
                sequence: i as u32,
                log_time: 1_000 + i as u64 * 3_000_000,
                publish_time: 1_000 + i as u64 * 3_000_000,
            };
            w.write_to_known_channel(&header, &data).unwrap();
        }
    }
    w.finish().unwrap();
    path
}

/// Every file under `dir` (relative name -> bytes); folders by their files.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, into: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, into);
            } else {
                into.insert(p.strip_prefix(root).unwrap().into(), std::fs::read(&p).unwrap());
            }
        }
    }
    let mut files = BTreeMap::new();
    walk(dir, dir, &mut files);
    files
}

/// The names in `dir`, sorted.
pub fn names(dir: &Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

/// The names in `dir` other than the raw folders the tests make (`raw*`): the output folders
/// and anything left beside them.
pub fn outputs(dir: &Path) -> Vec<String> {
    names(dir).into_iter().filter(|n| !n.starts_with("raw")).collect()
}
