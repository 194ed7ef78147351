"""The golden scenario: the README's chain and its balancing-log walk-through, as commands,
and the digest of everything they write that a test can compare to the bit.

Used twice: by ``make_golden.py`` (run once, with the ``rip`` of the previous main, to
store ``golden.json``) and by ``tests/scenarios/test_golden.py`` (the same commands with
this checkout's ``rip``). It imports numpy and the standard library only, never
``rip_cli``, so the same file drives any version of the command line.

Each step runs ``rip ARGS`` in a subprocess (so each artefact's recorded command line is
the command's own, not the test runner's), from a scratch folder in which ``configs`` and
``data`` link to the checkout's, with the README's relative paths. A digest holds:

- every step's exit code and, with ``--json``, its JSON object on stdout;
- each ``.npz`` it wrote (or piped on stdout): per array its dtype, shape and the SHA-256 of
  its bytes (C order), plus its ``meta`` JSON;
- each CSV log it wrote (or piped): the SHA-256 of its bytes; each JSON report: its JSON.

The digest records the :func:`environment` it was made in (the numerical libraries'
versions, numpy's BLAS build, the processor and its vector extensions, by which OpenBLAS
picks its kernels), because "to the bit" holds within one environment only: the
refinement's iterations and the least squares' SVD round differently on another BLAS
kernel, about 1e-9 of a result, and outputs that count encoder steps turn that into whole
counts (measured between two machines: rho moved by 1.5e-9 relative, a verify's settled
pendulum angle by 14 %). No tolerance separates that from a change of behaviour, so
outputs are compared in the golden file's environment only.

Normalised out, as they vary from run to run or from checkout to checkout (found by
running the scenario twice in the previous main and once in this checkout, and diffing):
the scratch folder and checkout paths, the ``rip`` executable in a recorded command line,
the keys of :data:`VOLATILE_KEYS` (``created_utc``, ``version``), and the SHA-256 of an
artefact's whole file wherever a JSON or meta quotes it (it covers the meta's time; the
artefact is compared array by array instead, and the hash is replaced by the artefact's
name). No duration, timing or host name appears in any output. Pictures (``verify --plot``,
the report's HTML) are not run or compared: their bytes depend on the Matplotlib build; the
report's figures are compared through ``rip report --json``.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import subprocess
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

QUBE = "configs/qube_servo2.yaml"
PD = "configs/controllers/qube_decar_pd.yaml"
UPRIGHT_FIT = "data/qube2_decar_upright/qube_20230915T14*.csv.gz"
UPRIGHT_HELD = "data/qube2_decar_upright/qube_20230915T15*.csv.gz"

#: Keys whose values are wall-clock or installation facts, not results: replaced by
#: "<volatile>" wherever they occur in a JSON object or a meta. Running the scenario twice in
#: one checkout and once in another, these are the only keys whose values changed (besides
#: paths, the executable in a command line and artefact file hashes, handled below).
VOLATILE_KEYS = frozenset({"created_utc", "version"})


@dataclass(frozen=True)
class Step:
    """One command of the scenario.

    ``args``: ``rip``'s arguments; ``stdin_from``: the name of an earlier step whose standard
    output is piped into this one; ``json``: whether stdout is one JSON object; ``writes``:
    the files it writes (relative to the scratch folder), each digested after it ran.
    """

    name: str
    args: tuple[str, ...]
    writes: tuple[str, ...] = ()
    json: bool = True
    stdin_from: str | None = None


def _chain() -> list[Step]:
    """README, "The workflow, step by step" and "Shell pipelines", on small but real sizes
    (shorter logs, fewer Monte Carlo plants than `make demo`)."""
    o = "out/qube_servo2"
    return [
        Step("simulate_log", ("simulate", QUBE, "-o", f"{o}/log.csv", "--duration", "8", "--seed", "1", "--json"),
             (f"{o}/log.csv",)),
        Step("simulate_validate", ("simulate", QUBE, "-o", f"{o}/validate.csv", "--duration", "4", "--seed", "2",
                                   "--json"), (f"{o}/validate.csv",)),
        Step("identify", ("identify", f"{o}/log.csv", "-o", f"{o}/rho.npz", "--delay", "0", "--refine", "--compare",
                          QUBE, "--validate", f"{o}/validate.csv", "--json"), (f"{o}/rho.npz",)),
        Step("linearize", ("linearize", f"{o}/rho.npz", "-o", f"{o}/linear.npz", "--dt", "0.002", "--delay", "0",
                           "--json"), (f"{o}/linear.npz",)),
        Step("design", ("design", f"{o}/linear.npz", "-o", f"{o}/gains.npz", "--discrete", "--q", "5,50,0.1,0.5",
                        "--r", "1", "--json"), (f"{o}/gains.npz",)),
        Step("verify", ("verify", f"{o}/gains.npz", "--rig", QUBE, "--model", f"{o}/rho.npz", "--monte-carlo", "20",
                        "--report", f"{o}/verify.json", "--json"), (f"{o}/verify.json",)),
        Step("report", ("report", "--gains", f"{o}/gains.npz", "--rig", QUBE, "--model", f"{o}/rho.npz", "--verify",
                        f"{o}/verify.json", "-o", f"{o}/report.html", "--json")),
        Step("show_rho", ("show", f"{o}/rho.npz", "--json")),
        Step("show_gains", ("show", f"{o}/gains.npz", "--json")),
        Step("show_rig", ("show", QUBE, "--json")),
        # Shell pipelines: simulate | identify, linearize | design.
        Step("pipe_simulate", ("simulate", QUBE, "-o", "-", "--quiet", "--duration", "4"), json=False),
        Step("pipe_identify", ("identify", "-", "-o", "pipe/rho.npz", "--json"), ("pipe/rho.npz",),
             stdin_from="pipe_simulate"),
        Step("pipe_linearize", ("linearize", "pipe/rho.npz", "-o", "-", "--dt", "0.002", "--quiet"), json=False),
        Step("pipe_design", ("design", "-", "-o", "pipe/gains.npz", "--discrete", "--json"), ("pipe/gains.npz",),
             stdin_from="pipe_linearize"),
    ]


def _upright() -> list[Step]:
    """README, "Your lab's balancing logs and controller", with 20 Monte Carlo plants (the
    README: 200)."""
    o = "out/upright"
    return [
        Step("up_show_controller", ("show", PD, "--json")),
        Step("up_identify", ("identify", UPRIGHT_FIT, "--alpha-col", "theta", "--beta-col", "alpha", "--v-col",
                             "plant_input", "--controller", PD, "--refine", "--compare", QUBE, "--validate",
                             UPRIGHT_HELD, "--validate-window", "2", "-o", f"{o}/rho.npz", "--json"),
             (f"{o}/rho.npz",)),
        Step("up_verify_controller", ("verify", PD, "--rig", QUBE, "--model", f"{o}/rho.npz", "--monte-carlo", "20",
                                      "--json")),
        Step("up_linearize", ("linearize", f"{o}/rho.npz", "-o", f"{o}/linear.npz", "--dt", "0.002", "--json"),
             (f"{o}/linear.npz",)),
        Step("up_design", ("design", f"{o}/linear.npz", "-o", f"{o}/gains.npz", "--discrete", "--compare", PD,
                           "--json"), (f"{o}/gains.npz",)),
        Step("up_verify", ("verify", f"{o}/gains.npz", "--rig", QUBE, "--model", f"{o}/rho.npz", "--monte-carlo",
                           "20", "--report", f"{o}/verify.json", "--json"), (f"{o}/verify.json",)),
        Step("up_report", ("report", "--gains", f"{o}/gains.npz", "--rig", QUBE, "--model", f"{o}/rho.npz",
                           "--verify", f"{o}/verify.json", "--compare", PD, "-o", f"{o}/report.html", "--json")),
    ]


STEPS: tuple[Step, ...] = tuple(_chain() + _upright())


@dataclass
class Normaliser:
    """Replaces what varies between runs and checkouts by placeholders, in any JSON value."""

    replacements: list[tuple[str, str]] = field(default_factory=list)

    def text(self, s: str) -> str:
        for old, new in self.replacements:
            s = s.replace(old, new)
        return s

    def value(self, v, key: str | None = None):
        if key in VOLATILE_KEYS:
            return "<volatile>"
        if isinstance(v, dict):
            return {k: self.value(x, k) for k, x in v.items()}
        if isinstance(v, list):
            if key == "command" and v and isinstance(v[0], str):
                # The command line recorded in a meta: argv[0] is wherever rip is installed.
                return ["rip", *(self.value(x) for x in v[1:])]
            return [self.value(x) for x in v]
        if isinstance(v, str):
            return self.text(v)
        return v


def _normaliser(work: Path, checkout: Path) -> Normaliser:
    pairs = []
    for path, name in ((work, "<work>"), (checkout, "<checkout>")):
        for form in {str(path), str(path.resolve())}:
            pairs.append((form, name))
    pairs.sort(key=lambda p: -len(p[0]))  # the longest first: a path inside another
    return Normaliser(pairs)


#: Vector extensions of the processor that decide which kernels OpenBLAS and numpy's loops run.
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512_vnni")


def environment() -> dict:
    """What the bits of a numerical result depend on besides the code: the numerical
    libraries' versions, numpy's BLAS build, Python, the processor and its vector extensions."""
    found: dict = {}
    for name in ("numpy", "scipy", "pandas", "control"):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        found["blas"] = f"{blas.get('name')} {blas.get('version')}"
    except (TypeError, KeyError):  # a numpy without mode="dicts": its version above says it
        found["blas"] = None
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text()
    except OSError:
        cpuinfo = ""
    lines = cpuinfo.splitlines()
    model = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), None)
    flags = set(next((line.split(":", 1)[1].split() for line in lines if line.startswith("flags")), []))
    return {**found, "python": platform.python_version(), "machine": platform.machine(), "cpu": model,
            "simd": [f for f in SIMD_FLAGS if f in flags]}


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def npz_digest(data: bytes, norm: Normaliser) -> dict:
    """Each array's dtype, shape and SHA-256 of its C-order bytes; ``meta`` parsed and normalised."""
    out: dict = {"arrays": {}}
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        for key in sorted(npz.files):
            a = npz[key]
            if key == "meta":
                out["meta"] = norm.value(json.loads(str(a)))
                continue
            out["arrays"][key] = {"dtype": a.dtype.str, "shape": list(a.shape),
                                  "sha256": sha256(np.ascontiguousarray(a).tobytes())}
    return out


def file_digest(name: str, data: bytes, norm: Normaliser) -> dict:
    """The digest of a written file: an artefact array by array, a JSON report normalised,
    anything else (a CSV log) by its bytes."""
    if name.endswith(".npz"):
        return npz_digest(data, norm)
    if name.endswith(".json"):
        return {"json": norm.value(json.loads(data))}
    return {"sha256": sha256(data), "bytes": len(data)}


def prepare(work: Path, checkout: Path) -> None:
    """The scratch folder: ``configs`` and ``data`` linked to the checkout's, output folders made."""
    for name in ("configs", "data"):
        (work / name).symlink_to(checkout / name, target_is_directory=True)
    for sub in ("out/qube_servo2", "out/upright", "pipe"):
        (work / sub).mkdir(parents=True, exist_ok=True)


def run(rip: list[str], work: Path, checkout: Path, steps=STEPS) -> dict:
    """Run ``steps`` with the command ``rip`` (e.g. ``["/venv/bin/rip"]``) in the empty
    folder ``work``, prepared from ``checkout``; returns ``{step name: digest}``, each digest
    also holding the step's arguments."""
    prepare(work, checkout)
    norm = _normaliser(work, checkout)
    env = {**os.environ, "COLUMNS": "120", "NO_COLOR": "1"}
    for name in [k for k in env if k.startswith("RIP_")]:
        env.pop(name)  # RIP_STRICT, the limits: the defaults, as a user's first run
    stdout: dict[str, bytes] = {}
    result: dict = {}
    for step in steps:
        proc = subprocess.run([*rip, *step.args], cwd=work, env=env, capture_output=True,
                              input=stdout.get(step.stdin_from, b"") if step.stdin_from else None,
                              timeout=900)
        stdout[step.name] = proc.stdout
        written = {w: (work / w).read_bytes() for w in step.writes if (work / w).exists()}
        # An artefact's file hash covers its meta (time, version): each is named by its file,
        # wherever a later JSON or meta quotes it; its content is compared array by array.
        for name, data in [*written.items(), (f"<stdout of {step.name}>", proc.stdout)]:
            if name.endswith(".npz") or data.startswith(b"PK"):
                norm.replacements.append((sha256(data), f"<sha256 of {name}>"))
        entry: dict = {"args": list(step.args), "exit_code": proc.returncode}
        if step.json:
            try:
                entry["json"] = norm.value(json.loads(proc.stdout))
            except ValueError:
                entry["stdout_not_json"] = norm.text(proc.stdout.decode(errors="replace"))[-2000:]
                entry["stderr"] = norm.text(proc.stderr.decode(errors="replace"))[-2000:]
        elif proc.stdout.startswith(b"PK"):
            entry["stdout"] = npz_digest(proc.stdout, norm)
        else:
            entry["stdout"] = {"sha256": sha256(proc.stdout), "bytes": len(proc.stdout)}
        entry["files"] = {w: file_digest(w, data, norm) for w, data in written.items()}
        result[step.name] = entry
    return result


def flatten(value, prefix: str = "") -> dict[str, str]:
    """``{dotted path: JSON text of the leaf}``: ``a.b[2].c`` for nested objects and lists.
    Leaves are compared as JSON text, so floats are compared to the bit (``repr`` round-trips)."""
    if isinstance(value, dict):
        out: dict[str, str] = {}
        for k, v in value.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out or {prefix: "{}"}
    if isinstance(value, list):
        out = {}
        for i, v in enumerate(value):
            out.update(flatten(v, f"{prefix}[{i}]"))
        return out or {prefix: "[]"}
    return {prefix: json.dumps(value)}


ABSENT = "<absent>"


def differences(old: dict, new: dict) -> list[tuple[str, str, str]]:
    """Every leaf that differs between two digests, as ``(path, old, new)``, sorted by path;
    a leaf present on one side only has :data:`ABSENT` on the other."""
    a, b = flatten(old), flatten(new)
    return [(k, a.get(k, ABSENT), b.get(k, ABSENT)) for k in sorted(a.keys() | b.keys()) if a.get(k) != b.get(k)]
