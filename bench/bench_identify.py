"""Least-squares identification: accuracy against the true rho, speed against the naive method.

Logs come from the simulator as ``rip simulate`` writes them (quantized encoders, the
rig's actuator delay, written to CSV and read back through ``rip_cli.identify.logs.read_log``),
20 s of open-loop excitation from the hanging rest.

1. Speed: ``LeastSquaresIdentifier().fit`` on 20 s at 1 kHz (QUBE, 2048 counts/rev),
   median CPU time, against the notes' method done naively on the same data
   (``np.gradient`` twice, the regressors of (9-10)/(9-11), ``np.linalg.lstsq``), whose
   error is printed too.
2. Accuracy: QUBE and SRV02 at 1 kHz / 2048 counts, QUBE at 500 Hz /
   4096 counts, and both shipped rig files as they are (the SRV02's is 500 Hz / 4096
   counts with one sample of input delay), over several excitation seeds;
   targets 2 % for rho1…rho4, rho6, rho7 and 10 % for rho5.
3. Excitations: which ``simulate.excitation`` settings swing the pendulum widely
   enough on both rigs, with the arm travel they cost.
4. Calibration of the standard errors: RMS of (estimate - truth) / std over seeds
   (1 = the reported std matches the scatter).

Run as ``python bench/bench_identify.py`` (about 20 s on one core);
``--quick`` for fewer seeds.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import median_cpu  # noqa: E402

from rip_cli.core.csvtable import format_log  # noqa: E402
from rip_cli.identify.leastsquares import LeastSquaresIdentifier  # noqa: E402
from rip_cli.identify.logs import LogOptions, read_log  # noqa: E402
from rip_cli.loop.simulate import excitation, n_samples, simulate_rig  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402

QUBE = ROOT / "configs/qube_servo2.yaml"
SRV02 = ROOT / "configs/srv02_rotpen.yaml"
DURATION = 20.0
#: The excitation this bench recommends as `rip simulate`'s default.
RECOMMENDED = ("multisine", 5.0, (0.5, 3.0))
SMALL_SWINGS = ("multisine", 2.0, (0.1, 10.0))
TARGET = np.array([0.02, 0.02, 0.02, 0.02, 0.10, 0.02, 0.02])


def rig_at(path, dt=None, cpr=None):
    rig = load_rig(path)
    if dt is None:
        return rig
    return dataclasses.replace(rig, sensors=dataclasses.replace(rig.sensors, sample_time=dt, alpha_cpr=cpr, beta_cpr=cpr))


def log_of(rig, kind, amplitude, band, seed):
    """Simulate, write the CSV as `rip simulate` does, read it back: (segments, simulation)."""
    dt = rig.sensors.sample_time
    v = excitation(kind, n_samples(DURATION, dt), dt, amplitude, seed, band)
    sim = simulate_rig(rig, DURATION, v=v, excitation_name=kind, seed=seed)
    data = format_log(sim.columns())
    delay = rig.actuator.delay if rig.actuator else 0
    return read_log(data, "bench log", LogOptions(delay=delay)), sim


def naive(seg):
    """The notes' (9-8)…(9-13) done naively: np.gradient derivatives, lstsq, no filtering."""
    dt = seg.dt
    ad = np.gradient(seg.alpha, dt)
    bd = np.gradient(seg.beta, dt)
    add = np.gradient(ad, dt)
    bdd = np.gradient(bd, dt)
    s, c = np.sin(seg.beta), np.cos(seg.beta)
    G = np.stack([c * add, ad**2 * s * c, -bd, s], axis=1)
    r2, r3, r5, r7 = np.linalg.lstsq(G, bdd, rcond=None)[0]
    F = r3 * s * s * add - r2 * c * bdd + 2 * r3 * ad * bd * s * c + r2 * bd**2 * s
    H = np.stack([-add, -ad, seg.v], axis=1)
    r1, r4, r6 = np.linalg.lstsq(H, F, rcond=None)[0]
    return np.array([r1, r2, r3, r4, r5, r6, r7])


def pct(values):
    return " ".join(f"{100 * v:+7.3f}" for v in values)


def speed():
    print("1. Speed: least squares on 20 s at 1 kHz (QUBE, 2048 counts/rev), median CPU time of 9 runs")
    rig = rig_at(QUBE, 1e-3, 2048)
    segments, _ = log_of(rig, *RECOMMENDED, seed=0)
    true = rig.plant.rho()
    # warm-up first: imports and caches
    ours = median_cpu(lambda: LeastSquaresIdentifier().fit(segments), 9, warmup=True)
    ref = median_cpu(lambda: naive(segments[0]), 9, warmup=True)
    est = LeastSquaresIdentifier().fit(segments).rho_
    ref_est = naive(segments[0])
    print(f"   rip LeastSquaresIdentifier.fit : {ours * 1e3:8.1f} ms   (target <= 200 ms)")
    print(f"   naive np.gradient + lstsq      : {ref * 1e3:8.1f} ms   ratio rip / naive = {ours / ref:.2f}")
    print(f"   error [%] rho1..rho7  rip      : {pct((est - true) / true)}")
    print(f"   error [%] rho1..rho7  naive    : {pct((ref_est - true) / true)}")
    print()
    return ours


CASES = [
    ("QUBE 1 kHz, 2048 cpr", lambda: rig_at(QUBE, 1e-3, 2048)),
    ("QUBE 500 Hz, 4096 cpr", lambda: rig_at(QUBE, 2e-3, 4096)),
    ("SRV02 1 kHz, 2048 cpr", lambda: rig_at(SRV02, 1e-3, 2048)),
    ("qube_servo2.yaml (500 Hz, 2048)", lambda: rig_at(QUBE)),
    ("srv02_rotpen.yaml (500 Hz, 4096)", lambda: rig_at(SRV02)),  # and 1 sample of delay
]


def accuracy(seeds):
    print(f"2. Accuracy: worst |error| over seeds {list(seeds)} [%], rho1..rho7; targets 2 % (10 % rho5)")
    all_pass = True
    z_scores = {}
    for exc in (RECOMMENDED, SMALL_SWINGS):
        kind, amp, band = exc
        print(f"   excitation {kind} {amp:g} V, {band[0]:g}-{band[1]:g} Hz")
        for label, make in CASES:
            rig = make()
            true = rig.plant.rho()
            errors, z = [], []
            for seed in seeds:
                segments, _ = log_of(rig, kind, amp, band, seed)
                fit = LeastSquaresIdentifier().fit(segments)
                errors.append((fit.rho_ - true) / true)
                z.append((fit.rho_ - true) / fit.std_)
            worst = np.max(np.abs(errors), axis=0)
            ok = bool(np.all(worst <= TARGET))
            if exc == RECOMMENDED:
                all_pass &= ok
                z_scores[label] = np.sqrt(np.mean(np.square(z), axis=0))
            print(f"     {label:33s} {' '.join(f'{100 * w:6.3f}' for w in worst)}   {'PASS' if ok else 'FAIL'}")
    print(f"   recommended excitation meets every target: {all_pass}")
    print()
    return all_pass, z_scores


def excitations(seeds):
    print("3. Excitations on the shipped rigs: pendulum swing from hanging (max |beta - pi|), arm travel,")
    print("   worst least-squares error over rho1..rho7 (rho3 alone in brackets), over seeds", list(seeds))
    candidates = [
        SMALL_SWINGS,
        ("multisine", 5.0, (0.1, 10.0)),
        ("multisine", 3.0, (0.5, 3.0)),
        RECOMMENDED,
        ("multisine", 8.0, (0.5, 3.0)),
        ("chirp", 5.0, (0.1, 10.0)),
        ("prbs", 5.0, (0.1, 10.0)),
    ]
    for kind, amp, band in candidates:
        cells = []
        for label, path in (("QUBE", QUBE), ("SRV02", SRV02)):
            rig = rig_at(path)
            true = rig.plant.rho()
            swing, arm, worst, worst3 = 0.0, 0.0, 0.0, 0.0
            for seed in seeds:
                segments, sim = log_of(rig, kind, amp, band, seed)
                err = np.abs((LeastSquaresIdentifier().fit(segments).rho_ - true) / true)
                swing = max(swing, float(np.max(np.abs(sim.beta - np.pi))))
                arm = max(arm, float(np.max(np.abs(sim.alpha))))
                worst = max(worst, float(np.max(err / TARGET * 0.02)))
                worst3 = max(worst3, float(err[2]))
            over = " OVER THE TOP" if swing > np.pi else ""
            cells.append(f"{label}: swing {swing:4.2f} rad, arm {arm:5.2f} rad, err {100 * worst:5.2f}% "
                         f"({100 * worst3:5.2f}%){over}")
        mark = "  <- recommended" if (kind, amp, band) == RECOMMENDED else (
            "  <- small swings (rip's first default)" if (kind, amp, band) == SMALL_SWINGS else "")
        print(f"   {kind:9s} {amp:4.1f} V {band[0]:g}-{band[1]:g} Hz | " + " | ".join(cells) + mark)
    print("   (err: the largest error scaled to the 2 % target, i.e. rho5's 10 % counts as 2 %)")
    print()


def calibration(z_scores):
    print("4. Standard errors: RMS of (estimate - true) / std over seeds, recommended excitation (1 = calibrated)")
    for label, z in z_scores.items():
        print(f"     {label:33s} {' '.join(f'{v:5.2f}' for v in z)}")
    print()


def main():
    quick = "--quick" in sys.argv
    seeds = range(2) if quick else range(4)
    ours = speed()
    ok, z = accuracy(seeds)
    excitations(range(2) if quick else range(3))
    calibration(z)
    print(f"summary: least squares {ours * 1e3:.1f} ms (<= 200 ms: {ours <= 0.2}); accuracy targets met: {ok}")


if __name__ == "__main__":
    main()
