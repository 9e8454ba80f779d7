"""Spray calibration from measured stripes: the forward model against the simulator, parameter
recovery within the stated uncertainty, honest misfits, bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import integrate

from paintopt.cli import main
from paintopt.paint import simulate
from paintopt.paint.calibrate import (
    CalibrationError,
    Stripe,
    along_profile,
    calibrate,
    read_stripe,
    scatter_noise,
    stripe_film,
    to_yaml,
)
from paintopt.paint.models import DoubleBetaModel, GaussianModel, make_model
from paintopt.problem import SpraySettings, parse_problem

TRUE_BETA = {"film_rate": 330.0, "beta1": 2.0, "beta2": 1.5, "width": 0.08, "length": 0.04}
H_REF = 0.15
NOISE = 0.5  # [um]
Y = np.arange(-0.07, 0.07, 0.001)


def _beta(p=TRUE_BETA) -> DoubleBetaModel:
    return DoubleBetaModel(a=p["width"] / 2, b=p["length"] / 2, beta1=p["beta1"], beta2=p["beta2"],
                           tmax=p["film_rate"])


def _sim_stripe(model, direction: str, *, speed: float, standoff: float, centre: float, y=Y) -> np.ndarray:
    """Film across a stripe from the paint simulator: a straight pass along world x over a panel at
    z = 0 with the gun at height ``standoff`` pointing down; ``along``: the gun turned 90 deg about
    its axis (the pattern's length across the stripe). Measured along world y at x = 0."""
    xs = np.linspace(-0.3, 0.3, 301)
    T = np.tile(np.eye(4), (len(xs), 1, 1))
    if direction == "across":  # tcp x = travel (+x), y = -y, z = down
        T[:, :3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    else:  # tcp x = world y (across the stripe), tcp y = world x (travel), z = down
        T[:, :3, :3] = np.array([[0.0, 1, 0], [1.0, 0, 0], [0, 0, -1.0]])
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = xs, centre, standoff
    t = (xs - xs[0]) / speed
    pts = np.c_[np.zeros_like(y), y, np.zeros_like(y)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(y), 1))
    r = simulate(T, t, np.ones(len(t), bool), pts, nrm, SpraySettings(), standoff=H_REF, model=model,
                 point_area=1e-6, max_step_fraction=0.02, depth_tolerance=0.1)
    return r.thickness_um


def _stripe(model, direction, *, speed=0.2, standoff=H_REF, centre=0.0, noise=NOISE, seed=0, name=None) -> Stripe:
    rng = np.random.default_rng(seed)
    film = _sim_stripe(model, direction, speed=speed, standoff=standoff, centre=centre)
    return Stripe(Path(name or f"{direction}-{speed}-{standoff}.csv"), Y.copy(), film + rng.normal(0, noise, len(Y)),
                  speed, standoff, direction)


def _write(path: Path, stripe: Stripe, *, header: bool = True, unit: str = "mm") -> Path:
    k = 1e3 if unit == "mm" else 1.0
    lines = ["# a stripe", f"# direction: {stripe.direction}"]
    if header:  # else speed and standoff come from the command line
        lines += [f"# speed_m_s: {stripe.speed}", f"# standoff_m: {stripe.standoff}"]
    lines.append(f"position_{unit},film_um")
    lines += [f"{p * k:.6f},{f:.5f}" for p, f in zip(stripe.position, stripe.film, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_forward_model_is_the_simulated_pass():
    # the fit's stripe film equals what the planner's simulator lays on a panel, also away from the
    # reference standoff (projection) and with the gun turned (along)
    m = _beta()
    for direction, h in (("across", H_REF), ("across", 0.2), ("along", 0.12)):
        sim = _sim_stripe(m, direction, speed=0.25, standoff=h, centre=0.004)
        s = Stripe(Path("x"), Y, sim, 0.25, h, direction)
        model = stripe_film(m, s, 0.004, H_REF)
        assert sim.max() > 10
        np.testing.assert_allclose(model, sim, rtol=5e-3, atol=0.02 * sim.max() / 100)


def test_along_profile_against_quadrature():
    m = DoubleBetaModel(a=0.045, b=0.02, beta1=2.7, beta2=1.3, tmax=250.0)
    for w in (0.0, 0.006, 0.017, 0.0199):
        half = 0.045 * math.sqrt(1 - (w / 0.02) ** 2)

        def rate(u, w=w):
            k = 1 - (u / 0.045) ** 2
            return 250.0 * k ** 1.7 * max(0.0, 1 - w * w / (0.02**2 * k)) ** 0.3 if k > 0 else 0.0

        want = integrate.quad(rate, -half, half, limit=200)[0] / 0.3
        assert float(along_profile(m, w, 0.3)) == pytest.approx(want, rel=1e-4, abs=1e-6)
    g = GaussianModel(sigma=0.01, tmax=100.0)
    np.testing.assert_allclose(along_profile(g, Y, 0.2), g.stroke_profile(Y, 0.2))


def test_beta_parameters_recovered_within_their_uncertainty():
    m = _beta()
    stripes = [
        _stripe(m, "across", speed=0.2, standoff=H_REF, centre=0.003, seed=1),
        _stripe(m, "across", speed=0.3, standoff=0.2, centre=-0.002, seed=2),
        _stripe(m, "along", speed=0.2, standoff=H_REF, centre=0.001, seed=3),
    ]
    cal = calibrate(stripes, reference_standoff=H_REF)
    assert not cal.held and not cal.misfit and not cal.warnings
    for k, v in TRUE_BETA.items():
        assert abs(cal.params[k] - v) < 3 * cal.sigma[k], (k, cal.params[k], cal.sigma[k])
        assert cal.sigma[k] < 0.05 * v  # and the uncertainty says something
    np.testing.assert_allclose(cal.offsets, [0.003, -0.002, 0.001], atol=3 * cal.offset_sigma.max() + 1e-6)
    # the residual is the noise put in; the scatter estimate finds it
    assert cal.rms_um == pytest.approx(NOISE, rel=0.15)
    assert cal.noise_um == pytest.approx(NOISE, rel=0.25)


def test_across_stripes_alone_hold_length_and_beta2():
    m = _beta()
    stripes = [_stripe(m, "across", seed=4), _stripe(m, "across", speed=0.4, seed=5, name="b.csv")]
    cal = calibrate(stripes, length=0.05, beta2=2.0)
    assert cal.held == {"length": 0.05, "beta2": 2.0}
    assert any("held" in w for w in cal.warnings) and not cal.misfit
    # the across profile is Tmax b B(1/2, beta2) (1 - u^2/a^2)^(beta1 - 1/2) / v: width and beta1 as
    # they are, film_rate trades against the held length and beta2
    for k in ("width", "beta1"):
        assert abs(cal.params[k] - TRUE_BETA[k]) < 3 * cal.sigma[k]
    from scipy.special import beta as B

    want = 330.0 * 0.02 * B(0.5, 1.5) / (0.025 * B(0.5, 2.0))
    assert abs(cal.params["film_rate"] - want) < 3 * cal.sigma["film_rate"]


def test_gaussian_recovered_and_beta_stripes_are_a_reported_misfit():
    g = GaussianModel(sigma=0.012, tmax=400.0)
    stripes = [_stripe(g, "across", seed=6), _stripe(g, "across", speed=0.3, standoff=0.18, seed=7, name="g2.csv")]
    cal = calibrate(stripes, model="gaussian", reference_standoff=H_REF)
    assert not cal.warnings
    assert abs(cal.params["gaussian_sigma"] - 0.012) < 3 * cal.sigma["gaussian_sigma"]
    assert abs(cal.params["film_rate"] - 400.0) < 3 * cal.sigma["film_rate"]
    # stripes of the double beta fitted with a Gaussian: the misfit shows, and is said
    m = _beta()
    bad = calibrate([_stripe(m, "across", seed=8), _stripe(m, "along", seed=9)], model="gaussian")
    assert bad.rms_um > 4 * NOISE and bad.misfit
    assert any(w.startswith("misfit") and "--model beta" in w for w in bad.warnings)
    assert "# WARNING: misfit" in to_yaml(bad)


def test_a_profile_cut_short_is_flagged():
    m = _beta()
    full = _stripe(m, "across", seed=14)
    keep = np.abs(full.position) < 0.025  # inside the 40 mm half-width
    cut = Stripe(Path("cut.csv"), full.position[keep], full.film[keep], full.speed, full.standoff)
    cal = calibrate([cut])
    assert any(w.startswith("cut.csv: the profile ends at") for w in cal.warnings)
    assert not any("profile ends" in w for w in calibrate([full]).warnings)


def test_scatter_noise_estimate():
    rng = np.random.default_rng(10)
    x = np.sort(rng.uniform(-0.05, 0.05, 1500))  # uneven spacing
    f = 80 * np.clip(1 - (x / 0.04) ** 2, 0, None) ** 1.5 + rng.normal(0, 0.7, len(x))
    assert scatter_noise(x, f) == pytest.approx(0.7, rel=0.1)


def test_cli_writes_a_spray_section_a_problem_accepts(tmp_path, capsys):
    m = _beta()
    a = _write(tmp_path / "a.csv", _stripe(m, "across", seed=11))
    b = _write(tmp_path / "b.csv", _stripe(m, "along", seed=12), header=False, unit="m")
    out = tmp_path / "spray.yaml"
    assert main(["calibrate", str(a), str(b), "--speed", "0.2", "--standoff", "0.15", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RMS residual" in text and str(out) in text
    spray = yaml.safe_load(out.read_text())["spray"]
    settings = SpraySettings(**spray)
    for k, v in TRUE_BETA.items():
        assert getattr(settings, k) == pytest.approx(v, rel=0.05)
    prob = parse_problem({"name": "p", "scene": {"part": {"kind": "flat_panel"}}, "spray": spray})
    assert isinstance(make_model(prob.spray), DoubleBetaModel)
    # a misfit still writes its YAML, warns, and exits 1
    assert main(["calibrate", str(a), "--speed", "0.2", "--standoff", "0.15", "--model", "gaussian",
                 "--out", str(tmp_path / "g.yaml")]) == 1
    assert "warning: misfit" in capsys.readouterr().out
    assert yaml.safe_load((tmp_path / "g.yaml").read_text())["spray"]["model"] == "gaussian"
    # without --out: stdout is the YAML alone, the summary on stderr
    assert main(["calibrate", str(a), "--speed", "0.2", "--standoff", "0.15"]) == 0
    got = capsys.readouterr()
    assert yaml.safe_load(got.out)["spray"]["model"] == "beta" and "RMS residual" in got.err


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("", "empty"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nposition_mm,thickness\n1,2\n", "line 3: no column film_um"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nfilm_um,x\n1,2\n", "line 3: no position column"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nposition_mm,film_um\n1,2\n2,nan\n3,4\n",
         "line 5, column film_um: film 'nan' is not a finite number"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nposition_mm,film_um\n1,2\nabc,3\n3,4\n",
         "line 5, column position_mm: position 'abc' is not a number"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nposition_mm,film_um\n1,2\n", "1 data row; a stripe profile needs"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nposition_mm,film_um\n", "0 data rows"),
        ("# standoff_m: 0.15\nposition_mm,film_um\n1,2\n2,3\n3,4\n", "speed_m_s unknown"),
        ("# speed_m_s: -1\n# standoff_m: 0.15\nposition_mm,film_um\n1,2\n2,3\n3,4\n", "header speed_m_s: must be in"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\nposition_mm,film_um\n1,2\n2,3,4\n3,4\n", "line 5: 3 fields"),
        ("# speed_m_s: 0.2\n# standoff_m: 0.15\n# direction: sideways\nposition_mm,film_um\n1,2\n2,3\n3,4\n",
         "header direction: must be across or along"),
    ],
)
def test_bad_stripe_files_one_line_error(tmp_path, capsys, content, expected):
    bad = tmp_path / "stripe.csv"
    bad.write_text(content)
    out = tmp_path / "spray.yaml"
    assert main(["calibrate", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert f"{bad}: " in err and expected in err, err
    assert not out.exists() and not list(tmp_path.glob(".spray.yaml.*"))
    with pytest.raises(CalibrationError, match="stripe.csv"):
        read_stripe(bad)


def test_command_line_and_file_must_agree(tmp_path):
    f = _write(tmp_path / "a.csv", _stripe(_beta(), "across", seed=13))
    with pytest.raises(CalibrationError, match="the file says 0.2 m/s, the command line 0.3 m/s"):
        read_stripe(f, speed=0.3)
    s = read_stripe(f, speed=0.2)
    np.testing.assert_allclose(s.position, Y, atol=1e-9)
    with pytest.raises(CalibrationError, match="--reference-standoff"):
        calibrate([s, Stripe(Path("b"), s.position, s.film, 0.2, 0.2)])
