#!/usr/bin/env python3
"""Checks a `dyad simulate` CSV output against its truth.json, reading only the files.

Independent of the simulator's code: it parses the CORC CSVs with pandas and verifies that
every injected property can be seen in the data. Usage: check_sim.py DIR [--report FILE.json]
Exits non-zero with a list of failures; prints the measured figures.
"""
import json
import pathlib
import re
import sys

import numpy as np
import pandas as pd

NAME = re.compile(r"^(Patient|Therapist)(\d+)_X2_SRA_([AB])_(\d\d)-(\d\d)-(\d{4})_(\d\d)-(\d\d)-(\d\d)\.csv$")
MIRROR = [2, 3, 0, 1]
failures = []
report = {}


def check(cond, what):
    if not cond:
        failures.append(what)


def load(path):
    df = pd.read_csv(path, skipinitialspace=True)
    return df


def episodes_mask(t, intervals):
    m = np.zeros(len(t), bool)
    for a, b in intervals:
        m |= (t >= a) & (t < b)
    return m


def runs_filtered(on, t, shortest_s):
    """Flips runs of `on` shorter than shortest_s (first short gaps, then short contacts)."""
    on = on.copy()
    for value in (False, True):
        edges = np.flatnonzero(np.diff(on.astype(np.int8))) + 1
        bounds = np.concatenate([[0], edges, [len(on)]])
        for a, b in zip(bounds[:-1], bounds[1:]):
            if on[a] == value and 0 < a and b < len(on) and t[b] - t[a] < shortest_s:
                on[a:b] = not value
    return on


def onsets(state, t):
    """Heel strikes from the foot plate with a minimal debounce: contacts and swing gaps shorter
    than 12 ms are ignored (the simulator adds contact bounce and spurious blips)."""
    contact = runs_filtered(state > 0, t, 0.012)
    return t[np.flatnonzero(contact[1:] & ~contact[:-1]) + 1]


def robust_line(x, y):
    """Least-squares line, refitted without points more than 20 ms off (a partner that has
    stopped sending leaves a stale stamp)."""
    f = np.polyfit(x, y, 1)
    keep = np.abs(y - np.polyval(f, x)) < 0.02
    return np.polyfit(x[keep], y[keep], 1)


def nearest(a, b):
    """For each value of a, distance to the nearest value of b."""
    if len(b) == 0:
        return np.full(len(a), np.inf)
    i = np.clip(np.searchsorted(b, a), 1, len(b) - 1)
    return np.minimum(np.abs(a - b[i - 1]), np.abs(a - b[i]))


def main():
    out = pathlib.Path(sys.argv[1])
    truth = json.loads((out / "truth.json").read_text())
    p = truth["params"]
    csvs = sorted(x.name for x in out.glob("*.csv"))
    check(len(csvs) == 2 * p["dyads"] * p["sessions"], f"expected {2 * p['dyads'] * p['sessions']} CSVs, found {len(csvs)}")
    for c in csvs:
        check(NAME.match(c) is not None, f"file name {c} does not follow the CORC scheme")
    floor_pos = np.array(truth["noise_floor"]["position_rad"])
    floor_vel = np.array(truth["noise_floor"]["velocity_rad_s"])
    report["noise_floor_deg"] = np.degrees(floor_pos).round(3).tolist()
    report["noise_floor_deg_s"] = np.degrees(floor_vel).round(3).tolist()
    check(np.all((np.degrees(floor_pos) > 1.0) & (np.degrees(floor_pos) < 3.0)), f"position noise floor {np.degrees(floor_pos)} deg not within 1-3 deg")

    hs_hit = hs_total = 0
    false_onsets = 0
    offset_err = []
    b1_sq = np.zeros(8)
    b2_sq = np.zeros(8)
    n_base = 0
    pull = []
    abnormal_checks = []
    asym = []
    for d in truth["dyads"]:
        dyad = d["dyad"]
        for s in d["sessions"]:
            pf = out / s["files"]["patient_csv"]
            tf = out / s["files"]["therapist_csv"]
            header = pf.read_text().split("\n", 1)[0]
            check(header.startswith("time, JointPositions_1, "), f"{pf.name}: header not in CORC layout")
            check(all(h.startswith(" ") for h in header.split(",")[1:]), f"{pf.name}: a header name lacks its leading space")
            P, T = load(pf), load(tf)
            for name, df, role in ((pf.name, P, "patient"), (tf.name, T, "therapist")):
                r = s["rows"]
                dup = int(df.duplicated().sum())
                check(dup == r[f"{role}_duplicated"], f"{name}: {dup} duplicated rows, truth says {r[role + '_duplicated']}")
                check(len(df) == r[f"{role}_written"], f"{name}: {len(df)} rows, truth says {r[role + '_written']}")
                t = df["time"].drop_duplicates().to_numpy()
                dt = np.diff(t)
                check(np.all(dt > 0), f"{name}: time not increasing")
                med = np.median(dt)
                rate = 1 / np.mean(dt[dt < 1.8 * med])
                check(318 <= rate <= 334, f"{name}: rate {rate:.1f} Hz outside 318-333")
                lo, hi = np.percentile(dt, [1, 99])
                check(lo >= 0.002995 and hi <= 0.003150, f"{name}: intervals {lo*1e3:.3f}-{hi*1e3:.3f} ms (1st-99th percentile) outside 1/333-1/318 s")
                gaps = int(np.sum(dt > 1.8 * med))
                check((gaps > 0) == (r[f"{role}_dropped"] > 0), f"{name}: {gaps} gaps but {r[role + '_dropped']} dropped rows in truth")
            P = P.drop_duplicates("time").reset_index(drop=True)
            T = T.drop_duplicates("time").reset_index(drop=True)
            tp, tt = P["time"].to_numpy(), T["time"].to_numpy()

            # Heel strikes: foot-plate onsets at the truth times (within one sample).
            hs = s["heel_strikes"]
            for leg, col in (("left", "AnklePositionActual_1"), ("right", "AnklePositionActual_2")):
                on = onsets(P[col].to_numpy(), tp)
                truth_hs = np.array(hs[f"patient_{leg}_s"])
                dist = nearest(truth_hs, on)
                hs_hit += int(np.sum(dist <= 0.0035))
                hs_total += len(truth_hs)
                false_onsets += int(np.sum(nearest(on, truth_hs) > 0.0035))
                # The hip is near its stride maximum at heel strike.
                hip = P[f"JointPositions_{1 if leg == 'left' else 3}"].to_numpy()
                at_hs = np.interp(truth_hs, tp, hip)
                walking = episodes_mask(tp, [(e["walk_start_patient_s"] + 3, e["walk_stop_patient_s"] - 3) for e in s["episodes"]])
                check(np.mean(at_hs) > np.percentile(hip[walking], 70), f"dyad {dyad} {leg}: hip at heel strike not near its maximum")

            # Clock offset from TimeInteractionSubscription in both directions (NTP-like).
            c = s["clock"]
            drift = 1 + c["drift_ppm"] * 1e-6
            ma = P["TimeInteractionSubscription"].to_numpy() > 0
            mb = T["TimeInteractionSubscription"].to_numpy() > 0
            fa = robust_line(tp[ma], P["TimeInteractionSubscription"].to_numpy()[ma])  # t_B ≈ fa0 t_A + fa1 − latency
            fb = robust_line(T["TimeInteractionSubscription"].to_numpy()[mb], tt[mb])  # t_B ≈ fb0 t_A + fb1 + latency
            est_offset = 0.5 * (fa[1] + fb[1])
            est_drift = 0.5 * (fa[0] + fb[0])
            offset_err.append(abs(est_offset - c["offset_s"]))
            check(abs(est_drift - drift) < 20e-6, f"dyad {dyad} s{s['session']}: drift estimate {(est_drift - 1) * 1e6:.1f} ppm vs {c['drift_ppm']:.1f}")

            # Stiffness columns follow the truth blocks.
            for b in s["blocks"]:
                m = (tp >= b["start_patient_s"] + 0.01) & (tp < b["end_patient_s"] - 0.01)
                if m.any():
                    k = P.loc[m, "DyadicJointStiffness_1"].to_numpy()
                    check(np.all(np.abs(k - b["stiffness_patient_nm_per_rad"][0]) < 1e-6), f"dyad {dyad}: stiffness column differs from block")
                    tb = (tp[m] - tp[m][0]) * 0 + c["offset_s"] + drift * tp[m]
                    mt = (tt >= tb[0] + 0.01) & (tt < tb[-1] - 0.01)
                    kt = T.loc[mt, "DyadicJointStiffness_1"].to_numpy()
                    check(np.all(np.abs(kt - b["stiffness_therapist_nm_per_rad"][0]) < 1e-6), f"dyad {dyad}: therapist stiffness differs from block")

            # greenButton episodes.
            on = P["greenButton"].to_numpy() > 0.5
            expect = episodes_mask(tp, [iv for e in s["episodes"] for iv in e["green_button_patient_s"]])
            check(np.mean(on == expect) > 0.999, f"dyad {dyad}: greenButton differs from truth episodes")
            first = s["episodes"][0]
            standing = tp < first["green_button_patient_s"][0][0]
            check(np.ptp(P.loc[standing, "JointPositions_2"]) < 0.15, f"dyad {dyad}: not standing before the first episode")

            # Therapist on the patient's time base (truth clock), episodes only, walking.
            t_on_b = c["offset_s"] + drift * tp
            walk = expect & episodes_mask(tp, [(e["walk_start_patient_s"] + 3, e["walk_stop_patient_s"] - 3) for e in s["episodes"]])
            tq = np.stack([np.interp(t_on_b, tt, T[f"JointPositions_{j + 1}"]) for j in range(4)] + [np.interp(t_on_b, tt, T[f"JointVelocities_{j + 1}"]) for j in range(4)], 1)[walk]
            pq = np.stack([P[f"JointPositions_{j + 1}"].to_numpy() for j in range(4)] + [P[f"JointVelocities_{j + 1}"].to_numpy() for j in range(4)], 1)[walk]
            mirror8 = MIRROR + [m + 4 for m in MIRROR]
            b1_sq += np.sum((tq - pq[:, mirror8]) ** 2, 0)
            # Per-phase mean of the therapist, phase from the patient's mirrored-leg heel strikes.
            pred = np.zeros_like(tq)
            for j in range(8):
                leg = "right" if (j % 4) < 2 else "left"
                strikes = np.array(hs[f"patient_{leg}_s"])
                tw = tp[walk]
                k = np.searchsorted(strikes, tw) - 1
                ok = (k >= 0) & (k < len(strikes) - 1)
                phase = np.zeros(len(tw))
                phase[ok] = (tw[ok] - strikes[k[ok]]) / (strikes[k[ok] + 1] - strikes[k[ok]])
                bins = np.clip((phase * 100).astype(int), 0, 99)
                sums = np.bincount(bins, tq[:, j], 100)
                cnt = np.maximum(np.bincount(bins, None, 100), 1)
                pred[:, j] = (sums / cnt)[bins]
            b2_sq += np.sum((tq - pred) ** 2, 0)
            n_base += len(tq)

            # Coupling: in stiffer blocks the patient's mean stride moves toward the therapist's.
            # Per phase bin and patient joint j (therapist joint mirrored), pooled over joints:
            # s_b = sum <patient_b - patient_all, therapist_all - patient_all> / sum |therapist_all - patient_all|^2.
            tw = tp[walk]
            per_joint = []
            for j in range(4):
                strikes = np.array(hs["patient_left_s" if j < 2 else "patient_right_s"])
                k = np.searchsorted(strikes, tw) - 1
                ok = (k >= 0) & (k < len(strikes) - 1)
                ph = np.zeros(len(tw))
                ph[ok] = (tw[ok] - strikes[k[ok]]) / (strikes[k[ok] + 1] - strikes[k[ok]])
                bins = np.clip((ph * 50).astype(int), 0, 49)
                per_joint.append((ok, bins))

            def mean_of(x, m, bins):
                return np.bincount(bins[m], x[m], 50) / np.maximum(np.bincount(bins[m], None, 50), 1)

            for b in s["blocks"]:
                in_block = (tw >= b["start_patient_s"] + 1) & (tw < b["end_patient_s"])
                num = den = 0.0
                enough = True
                for j, (ok, bins) in enumerate(per_joint):
                    mb_ = ok & in_block
                    if mb_.sum() < 1500 or np.any(np.bincount(bins[mb_], None, 50) <= 5):
                        enough = False
                        break
                    pat_all, ther_all = mean_of(pq[:, j], ok, bins), mean_of(tq[:, MIRROR[j]], ok, bins)
                    toward = ther_all - pat_all
                    num += (mean_of(pq[:, j], mb_, bins) - pat_all) @ toward
                    den += toward @ toward
                if enough:
                    pull.append((dyad, b["stiffness_patient_nm_per_rad"][0], num / den))

            # Abnormal strides are visible: duration off the median, and smaller knee excursion.
            for leg in ("left", "right"):
                strikes = np.array(hs[f"patient_{leg}_s"])
                durations = np.diff(strikes)
                med = np.median(durations)
                knee = P[f"JointPositions_{2 if leg == 'left' else 4}"].to_numpy()
                for a in s["abnormal_strides"]:
                    if a["leg"] != leg:
                        continue
                    dur = a["end_s"] - a["start_s"]
                    m = (tp >= a["start_s"]) & (tp < a["end_s"])
                    ref = (tp >= a["start_s"] - 3 * med) & (tp < a["start_s"] - med)
                    if ref.sum() < 10:
                        continue
                    visible = abs(dur / med - 1) > 0.15 and (np.min(knee[m]) > np.min(knee[ref]) + 0.05)
                    abnormal_checks.append(visible)
            if s["session"] == 1:
                # Left/right asymmetry: rms distance between the mean left and the mean right
                # stride (hip and knee, 50 phase bins), the quantity the paper's latent
                # left/right distances summarise.
                mean_stride = {}
                for leg, cols in (("left", (1, 2)), ("right", (3, 4))):
                    strikes = np.array(hs[f"patient_{leg}_s"])
                    k = np.searchsorted(strikes, tp) - 1
                    ok = walk & (k >= 0) & (k < len(strikes) - 1)
                    ph = (tp[ok] - strikes[k[ok]]) / (strikes[k[ok] + 1] - strikes[k[ok]])
                    bins = np.clip((ph * 50).astype(int), 0, 49)
                    cnt = np.maximum(np.bincount(bins, None, 50), 1)
                    mean_stride[leg] = np.concatenate([np.bincount(bins, P[f"JointPositions_{c}"].to_numpy()[ok], 50) / cnt for c in cols])
                asym.append(float(np.sqrt(np.mean((mean_stride["left"] - mean_stride["right"]) ** 2))))

    report["heel_strikes_found_fraction"] = hs_hit / max(hs_total, 1)
    report["false_onsets_fraction"] = false_onsets / max(hs_total, 1)
    check(hs_hit >= 0.99 * hs_total, f"only {hs_hit}/{hs_total} truth heel strikes have a foot-plate onset within one sample")
    check(false_onsets <= 0.01 * hs_total, f"{false_onsets} foot-plate onsets match no truth heel strike")
    report["offset_error_max_ms"] = 1e3 * max(offset_err)
    check(max(offset_err) < 0.003, f"clock offset from time stamps off by up to {max(offset_err) * 1e3:.2f} ms")
    b1 = np.sqrt(b1_sq / n_base)
    b2 = np.sqrt(b2_sq / n_base)
    floor = np.concatenate([floor_pos, floor_vel])
    report["baseline_mirror_copy_over_floor"] = (b1 / floor).round(2).tolist()
    report["baseline_phase_mean_over_floor"] = (b2 / floor).round(2).tolist()
    check(np.all(b1 >= 3 * floor), f"mirrored-copy baseline only {b1 / floor} x the floor")
    check(np.all(b2 >= 3 * floor), f"per-phase-mean baseline only {b2 / floor} x the floor")
    # Stiffer blocks pull the patient toward the therapist: the shift s_b grows with K_p
    # (pooled over dyads and sessions).
    pull = np.array(pull)
    corr = float(np.corrcoef(pull[:, 1], pull[:, 2])[0, 1]) if len(pull) > 3 else 0.0
    report["stiffness_vs_patient_shift_toward_therapist_correlation"] = corr
    check(corr > 0.4, f"stiffness does not visibly pull the patient toward the therapist (correlation {corr:.2f} over {len(pull)} blocks)")
    report["abnormal_visible_fraction"] = float(np.mean(abnormal_checks)) if abnormal_checks else None
    check(len(abnormal_checks) > 0 and np.mean(abnormal_checks) > 0.8, f"abnormal strides not visible in the data ({np.mean(abnormal_checks) if abnormal_checks else 'none'})")
    report["left_right_asymmetry_max_over_min"] = float(max(asym) / max(min(asym), 1e-6))
    check(max(asym) > 3 * min(asym), f"patients left-right asymmetries do not differ enough: {asym}")

    print(json.dumps(report, indent=1))
    if len(sys.argv) > 3 and sys.argv[2] == "--report":
        pathlib.Path(sys.argv[3]).write_text(json.dumps(report, indent=1))
    if failures:
        print(f"{len(failures)} checks failed:")
        for f in failures[:40]:
            print(" -", f)
        sys.exit(1)
    print("all simulator checks passed")


if __name__ == "__main__":
    main()
