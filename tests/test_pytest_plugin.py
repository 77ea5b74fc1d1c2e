"""The pytest plugin: a user's own repository guards their design with physics regressions."""

from __future__ import annotations

import shutil
from pathlib import Path

pytest_plugins = ["pytester"]

EXAMPLES = Path(__file__).resolve().parents[1] / "medusa_sim" / "examples"


def test_a_users_suite_guards_their_law_and_a_failure_explains_itself(pytester):
    """In a fresh folder with the user's law file: a test that asserts what the physics gives
    passes (CourseLOS converges on pf_line on the hulls, its dynamic margin is above 20 deg:
    53.5 deg for the built-in lookahead LOS it resembles), and one that asserts the impossible (a
    margin of 90 deg) fails with the margins and verdicts printed."""
    shutil.copy(EXAMPLES / "my_law.py", pytester.path / "my_law.py")
    pytester.makepyfile(test_design='''
        import pytest

        @pytest.fixture(scope="module")
        def validated(medusa):
            return medusa.validate("pf_line", law="my_law.py:CourseLOS", duration_s=60)

        def test_converges(validated):
            validated.assert_verdict("converged", mode="dynamic")
            validated.assert_margin_deg(min=20)

        def test_impossible_margin(validated):
            validated.assert_margin_deg(min=90)
    ''')
    result = pytester.runpytest_subprocess("-q")  # the plugin loads by its pytest11 entry point
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*pf_line (dynamic): phase margin below 90 deg: auv0: * deg*",
                                 "*auv0 | converged (peak * m) | PM * deg at * rad/s*"])
