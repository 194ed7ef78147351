"""User strings in figures are drawn as plain text: a `$` never starts matplotlib's math text
(docs/contract.md, Outputs)."""

from __future__ import annotations

import pytest

from tests.conftest import QUBE, run_rip

MATH = r"a $\frac{$ b"


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """A rig named with unbalanced math text, a log named like math text, and the chain on them."""
    d = tmp_path_factory.mktemp("math")
    rig = d / "rig.yaml"
    text = open(QUBE).read()
    rig.write_text(text.replace("name: qube-servo-2", f"name: '{MATH}'", 1))
    log = d / "$x^{$.csv"
    assert run_rip("simulate", rig, "-o", log, "--duration", "6", "--seed", "1", "-q").exit_code == 0
    assert run_rip("identify", log, "-o", d / "rho.npz", "-q").exit_code == 0
    assert run_rip("linearize", rig, "-o", d / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", d / "linear.npz", "-o", d / "gains.npz", "-q").exit_code == 0
    return d


def test_verify_plot_draws_a_rig_name_holding_dollars(hostile):
    plot = hostile / "verify.png"
    res = run_rip("verify", hostile / "gains.npz", "--rig", hostile / "rig.yaml", "--plot", plot)
    assert "Traceback" not in res.stderr and "ParseSyntax" not in res.stderr, res.stderr
    assert res.exit_code == 0, res.stderr
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_figures_draw_a_log_named_like_math_text(hostile):
    out = hostile / "report.html"
    res = run_rip("report", "--gains", hostile / "gains.npz", "--rig", hostile / "rig.yaml", "--model",
                  hostile / "rho.npz", "--log", hostile / "$x^{$.csv", "-o", out, "--duration", "4")
    assert "Traceback" not in res.stderr and "ParseSyntax" not in res.stderr, res.stderr
    assert res.exit_code == 0, res.stderr
    assert "data:image/png;base64," in out.read_text()


def test_plain_text_escapes_every_dollar_and_draws_it():
    from matplotlib.figure import Figure

    from rip_cli.verify.plot import plain_text

    assert plain_text(MATH) == r"a \$\frac{\$ b"
    fig = Figure()
    fig.suptitle(plain_text(MATH))
    fig.canvas.draw()  # math text would raise here
    assert fig.texts[0].get_text() == r"a \$\frac{\$ b"
