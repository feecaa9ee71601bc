"""The README (and docs/INTERNALS.md, where its internals moved) against the code: the scenario table is the scenario
file's row for row, the schema tables the schema's, every snippet runs, every command has its section, and the
bring-your-own-agent section comes second and states the env's observation and action layout."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
INTERNALS = ROOT / "docs" / "INTERNALS.md"  # the scenario table, the schemas, the pandas snippet


def test_readme_table_matches_scenario_file():
    toml_rows = {}
    for line in (ROOT / "risjam" / "scenario.toml").read_text().splitlines():
        m = re.match(r"^(\w+)\s*=\s*(.+?)\s*#\s*\[(paper|ours)\]\s*(.*)$", line)
        if m:
            toml_rows[m.group(1)] = (m.group(2), m.group(3))
    readme_rows = {}
    for line in INTERNALS.read_text().splitlines():
        m = re.match(r"^\| `(\w+)` \| `(.+?)` \| (paper|ours) \|", line)
        if m:
            readme_rows[m.group(1)] = (m.group(2), m.group(3))
    assert toml_rows, "no documented keys found in scenario.toml"
    assert readme_rows == toml_rows


def test_every_scenario_field_is_documented_in_the_file():
    from risjam.scenario import FIELD_TYPES

    text = (ROOT / "risjam" / "scenario.toml").read_text()
    documented = set(re.findall(r"^(\w+)\s*=.*#\s*\[(?:paper|ours)\]", text, flags=re.M))
    assert documented == set(FIELD_TYPES)


# --------------------------------------------------------------------------------------------- README code snippets
def _python_snippets() -> list[str]:
    text = (ROOT / "README.md").read_text() + INTERNALS.read_text()
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.M | re.S)


def _run(snippet: str) -> dict:
    """Execute a snippet as a script (as a reader pasting it into a file would); return its namespace."""
    env: dict = {"__name__": "__readme__"}
    exec(compile(snippet, "README.md", "exec"), env)
    return env


#: snippets that train an agent with Stable-Baselines3 (minutes, an optional extra): tests/test_byo.py flies the same
#: path (risjam.evaluate -> run directory -> plot --run -> compare) with a scripted policy instead
def _trains_sb3(snippet: str) -> bool:
    return "stable_baselines3" in snippet


def test_every_python_snippet_of_the_readme_runs(monkeypatch):
    snippets = [s for s in _python_snippets() if not _trains_sb3(s)]
    assert len(snippets) >= 2
    monkeypatch.chdir(ROOT)  # the snippets read the committed results/
    for snippet in snippets:
        _run(snippet)


def test_the_pandas_snippet_prints_its_result(monkeypatch, capsys):
    """Run as a script it prints the table (a bare expression on the last line would print nothing)."""
    (snippet,) = [s for s in _python_snippets() if "gathered_table(" in s]
    monkeypatch.chdir(ROOT)
    _run(snippet)
    out = capsys.readouterr().out
    assert "td3" in out and "mean_rate" in out


def test_readme_opens_with_the_two_fresh_machine_commands():
    """The first two code blocks: set up + the main job on the smoke profile; set up + the tests."""
    blocks = re.findall(r"^```bash\n(.*?)^```", (ROOT / "README.md").read_text(), flags=re.M | re.S)
    main, tests = blocks[0].strip(), blocks[1].strip()
    assert main.startswith("python3 -m venv .venv && . .venv/bin/activate && pip install -e .")
    assert "risjam reproduce-all --profile smoke" in main
    assert tests.startswith("python3 -m venv .venv && . .venv/bin/activate && pip install -e \".[test]\"")
    assert tests.endswith("python -m pytest -q")


def test_command_table_has_one_line_and_one_section_per_command():
    """Every CLI command: one row of the short table and a ### section with an example."""
    import typer.main

    from risjam.cli import app

    names = sorted(typer.main.get_command(app).commands)
    readme = (ROOT / "README.md").read_text()
    table = readme[readme.index("## Commands"):readme.index("### ", readme.index("## Commands"))]
    for name in names:
        assert re.search(rf"^\| `risjam {name}[` ]", table, flags=re.M), name
        section = re.search(rf"^### `risjam {name}[` ].*?\n```bash\nrisjam {name}", readme, flags=re.M | re.S)
        assert section, f"no section with an example for risjam {name}"


def test_readme_states_the_accepted_n():
    """--N: a positive multiple of 5, a 5 x N/5 array (scenario.py's alias); --N 25 is 5 x 5."""
    from risjam.errors import RisjamError
    from risjam.scenario import load_scenario

    readme = (ROOT / "README.md").read_text()
    assert "positive multiple of 5" in readme and "`--N 25` is 5 × 5" in readme
    sc = load_scenario(N=25)
    assert (sc.n_x, sc.n_y) == (5, 5)
    import pytest

    with pytest.raises(RisjamError):
        load_scenario(N=22)


def test_readme_pandas_snippet_gives_the_report_numbers(monkeypatch):
    """The snippet's per-system mean rate at T = 30 s is the claims module's, and an independent computation's."""
    import numpy as np
    import pandas as pd

    from risjam.stats.measures import measure

    (snippet,) = [s for s in _python_snippets() if "gathered_table(" in s]
    monkeypatch.chdir(ROOT)
    got = _run(snippet)["rate_30"]
    per_t = measure(ROOT / "results")["per_duration"]
    want = per_t[per_t.duration_s == 30].set_index(["algo", "n_elements"]).mean_rate
    assert got.sort_index().index.equals(want.sort_index().index)
    assert np.allclose(got.sort_index().to_numpy(), want.sort_index().to_numpy(), rtol=0, atol=1e-12)
    # independently of risjam: the rows at the landmarks' jammer, with plain pandas
    import json

    index = json.loads((ROOT / "results" / "gathered.json").read_text())["runs"]
    raw = pd.concat([pd.read_csv(next((ROOT / "results" / r["run"] / r["test"]).glob("episodes.csv*"))) for r in index])
    jam = pd.read_csv(ROOT / "results" / "landmarks.csv").set_index("name").loc["jammer"]
    at = raw[(raw.jammer_x == jam.x) & (raw.jammer_y == jam.y) & (raw.duration_s == 30)]
    plain = at.groupby(["algo", "n_elements"]).mean_rate.mean()
    assert np.allclose(got.sort_index().to_numpy(), plain.sort_index().to_numpy(), rtol=0, atol=1e-12)
    # the numbers of REPORT.md's per-duration table ("| td3 N=20 | 30.000 | 1.452 | ..."): every system, once
    report = (ROOT / "results" / "REPORT.md").read_text()
    quoted = {(a, int(n)): float(v) for a, n, v in
              re.findall(r"^\| ([\w-]+) N=(\d+) \| 30\.000 \| (\d+\.\d{3}) \|", report, flags=re.M)}
    assert set(quoted) == set(got.index) and ("td3", 20) in quoted
    for key, value in quoted.items():
        assert round(float(got[key]), 3) == value, key


def test_report_tables_are_generated_from_the_committed_csvs():
    """Nothing in the REPORT's verdict and measured tables is typed by hand: its generated section is what
    ``python -m risjam.stats.claims --report`` computes from the committed CSVs now."""
    from risjam.stats.report import generated_section, report_block

    results = ROOT / "results"
    assert generated_section(results / "REPORT.md") == report_block(results).strip("\n")
    assert (results / "claims.md").read_text() in report_block(results)


# ---------------------------------------------------------------------------------------- README schema tables
def _schema_comments() -> dict[str, dict[str, tuple[str, str]]]:
    """table name -> column -> (dtype, inline comment) as written in risjam/storage/schema.py."""
    out: dict[str, dict[str, tuple[str, str]]] = {}
    table = None
    lines = (ROOT / "risjam" / "storage" / "schema.py").read_text().splitlines()
    for prev, line in zip([""] + lines, lines):
        if re.match(r"^[A-Z_]+ = Table\($", prev):
            m = re.match(r'^    "(\w+)",$', line)
            table = m.group(1) if m else None
            if table:
                out[table] = {}
            continue
        if line.startswith(")"):
            table = None
        m = re.match(r'^\s+"(\w+)": "(\w+)",(?:\s+#\s*(.*))?$', line)
        if m and table is not None:
            out[table][m.group(1)] = (m.group(2), (m.group(3) or "").replace(" | ", ", "))
    return out


def test_readme_schema_tables_match_the_schema():
    """Columns, dtypes, doc and key of every documented table; a column's meaning is schema.py's comment on it."""
    from risjam.storage.schema import TABLES

    readme = INTERNALS.read_text()
    comments = _schema_comments()
    for name, table in TABLES.items():
        m = re.search(rf"^\*\*`{name}`\*\* — (.*) Key: `(.*)`\.\n\n\| column \| dtype \| meaning \|\n"
                      r"\|---\|---\|---\|\n((?:\|.*\|\n)+)", readme, flags=re.M)
        assert m, f"README documents no {name} table"
        assert m.group(1) == table.doc and m.group(2) == ", ".join(table.key)
        rows = re.findall(r"^\| `(\w+)` \| (\w+) \| (.*?) ?\|$", m.group(3), flags=re.M)
        assert [(c, d) for c, d, _ in rows] == list(table.columns.items()), name
        for col, _, meaning in rows:
            comment = comments.get(name, {}).get(col, ("", ""))[1]
            if comment:
                assert meaning.strip() == comment, f"{name}.{col}: README {meaning!r} vs schema {comment!r}"


def test_readme_is_short_and_brings_your_own_agent_second():
    """At most ~25 KB (the internals live in docs/); "Bring your own agent" is the first section after the setup
    commands and the introduction, and its observation / action layout is the simulator's."""
    from risjam.sim.batch import LOG_SINR_CLIP, OBS_DIM, POS_SCALE_M

    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 26_000
    sections = re.findall(r"^## (.*)$", readme, flags=re.M)
    assert sections[0] == "Bring your own agent" and sections[1] == "Commands"
    byo = readme[readme.index("## Bring your own agent"):readme.index("## Commands")]
    assert f"obs (B, {OBS_DIM}) float32" in byo
    assert f"(q_t − q_F) / {POS_SCALE_M:g} m" in byo and "V_t / V_max" in byo and f"clipped to ±{LOG_SINR_CLIP:g}" in byo
    assert "the N RIS phases, θ_n = π a_n, then the 3\naccelerations" in byo
    for needle in ("clips every entry to [−1, 1]", "--scripted", "--replace", "--sb3-trust", "weights_only=True",
                   "ties counting half", "within A's seed", ".csv.gz", "sb3-<zip stem>"):
        assert needle in byo, needle
    for doc in ("docs/INTERNALS.md", "docs/ARCHITECTURE.md"):
        assert f"]({doc})" in readme and (ROOT / doc).is_file()


def test_cli_help_agrees_with_the_readme():
    """The --help texts the README relies on: the default label, the figure range, the next-step hint."""
    import typer.main

    from risjam.cli import app

    cmd = typer.main.get_command(app)
    test_opts = {p.name: p.help for p in cmd.commands["test"].params}
    assert "sb3-<zip stem>" in test_opts["label"] and "--out in place" in test_opts["replace"].replace("\n", " ")
    assert "--sb3-trust" not in test_opts["sb3"] and "unpickles" in test_opts["sb3_trust"]
    plot_fig = next(p.help for p in cmd.commands["plot"].params if p.name == "fig")
    assert "4..16" in plot_fig and "4–16" in (ROOT / "README.md").read_text()
