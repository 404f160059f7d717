"""The README's example and examples/ run, from the repository root as they say."""

import re
import subprocess
import sys

from repo import ROOT


def run(code):
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_readme_example_drives_crisscross_and_prints_its_figures():
    readme = (ROOT / "python" / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    out = run(code)
    assert re.fullmatch(r"\d+ drivers, at fault: [\d.]+%, mean driving score: [\d.]+\n", out), out


def test_the_fusion_rule_example_scores_both_rules():
    out = run((ROOT / "python" / "examples" / "fusion_rule.py").read_text())
    assert re.fullmatch(r"\d+ instances; top-1 collides: [\d.]+% with this rule, [\d.]+% with mate's \(.+\)\n", out), out


def test_the_policy_example_measures_both_policies():
    out = run((ROOT / "python" / "examples" / "policy_figures.py").read_text())
    line = r"{}: \d+ drivers, at fault [\d.]+%, success [\d.]+%, score [\d.]+ \[[\d.]+, [\d.]+\]\n"
    assert re.fullmatch(line.format("keep speed") + line.format("cautious"), out), out
