"""Disc transducers on the real LIGGGHTS (micro bench): a disc exciter in a steel frame
drives the wave, a disc receiver records the force on its face alone."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import casedir
from test_stress_control import asdem_run

pytestmark = pytest.mark.liggghts

# the micro bench: a 12 mm wide wall; its soil stands ~13 mm high after compression
DISCS = ["excitation.diameter=0.008", "excitation.centre_height=0.006",
         "receiver.diameter=0.008", "receiver.centre_height=0.006"]


def static_receiver_force(case_dir) -> float:
    """The receiver's mean force along the path in the reference run: the soil's lateral
    pressure on it at rest."""
    _, reference = casedir.read_records(case_dir)
    return float(np.mean(reference.receiver_fy))


def test_disc_transducers_run_and_the_receiver_feels_its_face_only(tmp_path):
    whole, discs = tmp_path / "whole", tmp_path / "discs"
    whole.mkdir(), discs.mkdir()
    r1, wall_result = asdem_run(whole)
    r2, disc_result = asdem_run(discs, *DISCS)
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    # the disc's 50 mm2 against a wall of 12 mm x ~13 mm of soil: a third of the contact area
    f_wall, f_disc = static_receiver_force(whole / "case"), static_receiver_force(discs / "case")
    assert abs(f_wall) > 0 and abs(f_disc) < 0.8 * abs(f_wall), (f_wall, f_disc)
    # the wave still crosses: a disc drives it, a disc receives it
    assert disc_result["velocity"] > 0 and disc_result["dominant_frequency"] > 0
    assert (discs / "case" / "meshes" / "box.stl").read_text().count("facet normal") > 6
