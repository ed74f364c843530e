"""The course's assignments (quadtank.course): release, per-student variants, grading out of process."""

import ast
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest
import scipy.stats

from quadtank import course, nmpc, plant
from quadtank.cli import main
from quadtank.core import scales
from quadtank.course.catalogue import VAF_TOLERANCE
from quadtank.studies import toys

RIGHT_EDMD = """lift = lambda x: np.column_stack([x[:, 0], x[:, 1], x[:, 0] ** 2])
K = toys.edmd(lift(X), lift(Y))
ev, W = np.linalg.eig(K.T)
order = np.argsort(-ev.real)
eigenvalues = list(ev.real[order])
W = W.real[:, order]
i = int(np.argmax(np.abs(W[1])))
eigenfunction = list(W[:, i] / W[1, i])
"""


def _edmd_answers(v):
    X, Y = np.array(v["X"]), np.array(v["Y"])
    lift = lambda x: np.column_stack([x[:, 0], x[:, 1], x[:, 0] ** 2])  # noqa: E731
    ev, W = np.linalg.eig(toys.edmd(lift(X), lift(Y)).T)
    order = np.argsort(-ev.real)
    W = W.real[:, order]
    i = int(np.argmax(np.abs(W[1])))
    return {"eigenvalues": list(ev.real[order]), "eigenfunction": list(W[:, i] / W[1, i])}


def test_every_part_of_the_book_has_an_assignment_with_a_notebook():
    assert {a.part for a in course.ASSIGNMENTS.values()} >= {"theory", "identification", "NMPC", "statistics",
                                                                  "robustness"}
    for a in course.ASSIGNMENTS.values():
        nb = course.student_notebook(a.name)
        tags = [c.metadata.get("tags", []) for c in nb.cells if c.cell_type == "code"]
        assert sum("answer" in t for t in tags) >= 1 and sum("variant" in t for t in tags) == 1
        assert not any("check" in t for t in tags), a.name  # the checks stay with the instructor
        for i, cell in enumerate(nb.cells):
            if "answer" in cell.metadata.get("tags", []):
                assert nb.cells[i - 1].cell_type == "markdown", f"{a.name}: an answer cell without a task above it"
        text = "\n".join(c.source for c in nb.cells)
        assert "{solution}" not in text and "{exercise}" not in text and "course.check(" not in text
        digest = course.variant_digest(a.name, course.variant(a.name), None)
        assert nb.metadata["quadtank"] == {"assignment": a.name, "student": None, "variant": digest}


def test_the_reference_solutions_pass_and_wrong_answers_fail():
    v = course.variant("edmd")
    assert course.check("edmd", _edmd_answers(v))["score"] == 6.0
    wrong = course.check("edmd", {"eigenvalues": [0.9, 0.5, 0.1], "eigenfunction": [0.0, 1.0, -1.0]})
    assert wrong["status"] == "graded" and wrong["score"] == 3.0  # partial credit: three of them, the eigenfunction
    right = _significance_answers(course.variant("significance"))
    assert course.check("significance", right)["score"] == 5
    flipped = course.check("significance", {**right, "lower": "no" if right["lower"] == "yes" else "yes"})
    assert flipped["score"] == 4.0
    a, b = (np.array(x) for x in (course.variant("significance")["a"], course.variant("significance")["b"]))
    student = scipy.stats.ttest_ind(a, b, equal_var=True)  # Student's t, not Welch's
    near = course.check("significance", {"ratio": 1.0, "welch_p": student.pvalue, "welch_df": student.df,
                                         "lower": right["lower"]})
    assert near["score"] == 1.0  # the verdict alone
    for v in (course.variant("offset_free"), {"r": 0.02, "gamma1": 0.75, "gamma2": 0.65}):
        assert course.check("offset_free", _offset_answers(v), v)["score"] == 5.0
    book = course.variant("offset_free")  # Johansson's plant: near the offset at the textbook's rounded P- levels
    cfg = nmpc.NMPCConfig(r=book["r"])
    K = plant.dc_gain(plant.linearize(plant.P_MINUS.h, plant.P_MINUS.v))[:2]
    e = np.linalg.solve(K.T @ np.diag(np.asarray(cfg.q, float)[:2]), cfg.r * np.asarray(plant.P_MINUS.v))
    assert abs(float(np.abs(e).max()) / _offset_answers(book)["offset"] - 1) < 1e-2
    half = course.check("offset_free", {"offset": 1.0, "estimator": "ekf"})
    assert half["score"] == 0.0 and half["status"] == "graded"


def _significance_answers(v):
    a, b = np.array(v["a"]), np.array(v["b"])
    welch = scipy.stats.ttest_ind(a, b, equal_var=False)
    both = welch.pvalue < 0.01 and scipy.stats.mannwhitneyu(a, b).pvalue < 0.01
    return {"ratio": a.mean() / b.mean(), "welch_p": welch.pvalue, "welch_df": welch.df,
            "lower": "yes" if a.mean() < b.mean() and both else "no"}


def _offset_answers(v):
    import dataclasses

    rig = dataclasses.replace(plant.MINIMUM_PHASE, gamma1=v["gamma1"], gamma2=v["gamma2"])
    v0 = np.asarray(plant.P_MINUS.v)
    K = plant.dc_gain(plant.linearize(plant.steady_state(v0, rig), v0, rig))[:2]
    e = np.linalg.solve(K.T @ np.diag(np.asarray(nmpc.NMPCConfig().q, float)[:2]), v["r"] * v0)
    return {"offset": float(np.abs(e).max()), "estimator": "ekf_disturbance"}


ANSWERS = {"edmd": _edmd_answers, "significance": _significance_answers, "offset_free": _offset_answers}


@pytest.mark.parametrize("name", sorted(ANSWERS))
def test_a_neighbours_right_answers_earn_at_most_a_fifth_and_ones_own_earn_all(name):
    """30 students: each one's right answers score every point on their own variant, at most 1/5 on the next's."""
    top = course.ASSIGNMENTS[name].points
    variants = [course.student_variant(name, f"s{i:03d}", "course-key") for i in range(30)]
    for i, v in enumerate(variants):
        assert course.check(name, ANSWERS[name](v), v)["score"] == top, (name, i)
        neighbour = ANSWERS[name](variants[i - 1])
        assert course.check(name, neighbour, v)["score"] <= top / 5, (name, i)
        with pytest.raises(ValueError, match="hidden part"):  # a notebook's VARIANT is not enough to grade it
            if set(course.shown_part(name, v)) == set(v):
                raise ValueError("hidden part: none")  # every key is the student's data (no hidden parameters)
            course.check(name, ANSWERS[name](v), course.shown_part(name, v))


def test_a_neighbours_nmpc_settings_are_not_settings_of_ones_own_rig():
    """The NMPC answer carries the rig's level limit: a neighbour's settings earn nothing, before any run."""
    variants = [course.student_variant("nmpc_tuning", f"s{i:03d}", "course-key") for i in range(30)]
    for i, v in enumerate(variants):
        theirs = {"horizon": 10, "rd": 300.0, "level_max": variants[i - 1]["level_max"]}
        got = course.check("nmpc_tuning", {"my_config": theirs}, v, scale=scales.FAST)
        assert got["score"] == 0.0 and "level limit" in got["checks"][0]["message"], i


@pytest.mark.parametrize("answer, reason", [(None, "empty"), ([], "empty"), ("...", "empty"),
                                            ({"__missing__": "NameError"}, "missing"), (["a", "b", "c"], "number")])
def test_a_missing_empty_or_wrong_kind_of_answer_scores_zero_and_says_which(answer, reason):
    got = course.check("edmd", {"eigenvalues": answer, "eigenfunction": [0.0, 1.0, -1.0]})
    assert got["status"] == "missing_answer" and got["score"] == 2.0  # the eigenfunction earns its own points
    assert "`eigenvalues`" in got["message"] and reason in got["message"]
    blank = {c["name"]: c["message"] for c in got["checks"] if not c["passed"]}
    assert set(blank) == {"three eigenvalues", "the Koopman eigenvalues"}
    assert all("not answered" in m for m in blank.values())


def _dictionary_vaf(record_seed: int, answer: dict, scale=scales.PAPER) -> float:
    """The worst-tank hold-out VAF of a dictionary answer on a variant's record, as its notebook computes it."""
    from quadtank import koopman

    data, h = course.dictionary_record(record_seed, scale)
    d = koopman.dictionary(h[: data.n_train], answer["families"], answer["rbf"], answer["sigma"])
    return min(s["vaf"] for s in course.holdout_score(data, h, d, answer["alpha"]).values())


#: The solution's dictionary, and the one it names for a record where the default comes close.
DICTIONARIES = ({"families": ["h", "sqrt_abs"], "rbf": 0, "sigma": 20.0, "alpha": 1e-8},
                {"families": ["h", "sqrt_abs", "square"], "rbf": 0, "sigma": 20.0, "alpha": 1e-8})


def test_a_neighbours_dictionary_and_vaf_earn_nothing_and_ones_own_earn_all():
    """30 students at paper scale: each one's dictionary with the VAF it reaches on their record earns 5/5.

    A neighbour's (their dictionary, with the VAF it reached on their record) earns nothing: the VAF is
    not this record's. Every record is another (the draw has 2^31 of them).
    """
    variants = [course.student_variant("dictionary", f"s{i:03d}", "course-key") for i in range(30)]
    assert len({v["record_seed"] for v in variants}) == 30
    answers = []
    for i, v in enumerate(variants + variants[:1]):  # the first once more: the last student is its neighbour
        if i < len(variants):
            for candidate in DICTIONARIES:  # the solution's, then its h^2 variant where the default is close
                own = {**candidate, "vaf": _dictionary_vaf(v["record_seed"], candidate)}
                if course.check("dictionary", own, v, scale=scales.PAPER)["score"] == 5.0:
                    break
            else:
                raise AssertionError(f"student {i}: neither dictionary earns every point on record {v['record_seed']}")
            answers.append(own)
        if i > 0:  # the neighbour's answer, on this student's record
            theirs = course.check("dictionary", answers[i - 1], v, scale=scales.PAPER)
            assert theirs["score"] == 0.0 and "not your dictionary's" in theirs["checks"][0]["message"], i
    assert min(abs(a["vaf"] - b["vaf"]) for a, b in zip(answers, answers[1:])) > 1e3 * VAF_TOLERANCE


def test_the_dictionary_and_nmpc_assignments_grade_plain_data():
    right = DICTIONARIES[0]
    default = {"families": ["h", "sqrt_abs", "sin", "cos", "square", "abs"], "rbf": 8, "sigma": 20.0, "alpha": 8.8e-7}
    book = course.variant("dictionary")  # the book's record
    got = course.check("dictionary", {**right, "vaf": _dictionary_vaf(100, right)}, book, scale=scales.PAPER)
    assert got["score"] == 5.0, got
    blank = course.check("dictionary", right, book, scale=scales.PAPER)
    assert blank["status"] == "missing_answer" and blank["score"] == 0.0
    own_default = _dictionary_vaf(100, default)
    assert course.check("dictionary", {**default, "vaf": own_default}, scale=scales.PAPER)["score"] < 5.0
    bad = course.check("dictionary", {**right, "families": ["h", "cube"], "vaf": 99.0}, scale=scales.FAST)
    assert bad["score"] == 0.0 and "cube" in bad["checks"][0]["message"]
    limits = course.check("nmpc_tuning", {"my_config": nmpc.NMPCConfig(u_high=5.0)}, scale=scales.FAST)
    assert limits["score"] == 0.0 and "limits" in limits["checks"][0]["message"]


def test_each_student_gets_a_variant_of_their_own_drawn_from_the_secret(tmp_path):
    roster = tmp_path / "roster.csv"
    roster.write_text("student,name\ns001,Ada\ns002,Bo\n")
    paths = course.release("edmd", tmp_path / "out", roster, secret="course-key")
    assert [p.relative_to(tmp_path / "out").as_posix() for p in paths] == ["s001/edmd.ipynb", "s002/edmd.ipynb"]
    seen = []
    for p in paths:
        nb = nbformat.read(str(p), as_version=4)
        seen.append(_released_variant(p))
        assert nb.metadata["quadtank"]["student"] == p.parent.name
        assert "mu" not in seen[-1] and "lam" not in seen[-1] and "c" not in seen[-1]  # the hidden part stays out
    mine = course.student_variant("edmd", "s001", "course-key")
    assert seen[0] != seen[1] and seen[0] == course.shown_part("edmd", mine)
    assert course.student_variant("edmd", "s001", "another-key") != mine
    right_a = _edmd_answers(seen[0])  # computed from the snapshots the notebook holds
    assert course.check("edmd", right_a, mine)["score"] == 6.0
    theirs = course.student_variant("edmd", "s002", "course-key")
    assert course.check("edmd", right_a, theirs)["score"] <= 1.0  # another student's answer is not theirs
    with pytest.raises(ValueError, match="secret"):
        course.release("edmd", tmp_path / "again", roster)
    roster.write_text("student\ns001\ns001\n")
    with pytest.raises(ValueError, match="twice"):
        course.release("edmd", tmp_path / "again", roster, secret="k")


def _released_variant(path):
    nb = nbformat.read(str(path), as_version=4)
    cell = next(c for c in nb.cells if "variant" in c.metadata.get("tags", []))
    assert max(len(line) for line in cell.source.splitlines()) <= 79
    return ast.literal_eval(cell.source.split("VARIANT = ", 1)[1])


def test_the_secret_comes_from_a_private_file_or_the_environment_never_the_command_line(tmp_path, capsys,
                                                                                         monkeypatch):
    roster = tmp_path / "roster.csv"
    roster.write_text("student\ns001\n")
    secret = tmp_path / "secret.txt"
    secret.write_text("course-key\n")
    secret.chmod(0o644)
    release = ["assignments", "release", "edmd", "--students", str(roster)]
    assert main([*release, "--out", str(tmp_path / "a"), "--secret-file", str(secret)]) == 2
    assert "chmod 600" in capsys.readouterr().err
    secret.chmod(0o600)
    assert main([*release, "--out", str(tmp_path / "b"), "--secret-file", str(secret)]) == 0
    mine = course.shown_part("edmd", course.student_variant("edmd", "s001", "course-key"))
    assert _released_variant(tmp_path / "b" / "s001" / "edmd.ipynb") == mine
    monkeypatch.setenv(course.SECRET_VARIABLE, "course-key")
    assert main([*release, "--out", str(tmp_path / "c")]) == 0
    assert course.SECRET_VARIABLE not in os.environ  # forgotten before anything ran
    assert _released_variant(tmp_path / "c" / "s001" / "edmd.ipynb") == mine
    for bad, said in ((tmp_path / "none.txt", "cannot open"), (tmp_path, "regular file")):
        with pytest.raises(ValueError, match=said):
            course.read_secret(bad)
    link = tmp_path / "link.txt"
    link.symlink_to(secret)
    with pytest.raises(ValueError, match="link"):
        course.read_secret(link)
    capsys.readouterr()
    with pytest.raises(SystemExit):  # no --secret: a secret on the command line is readable by every process
        main([*release, "--out", str(tmp_path / "d"), "--secret", "course-key"])
    with pytest.raises(SystemExit):
        main(["assignments", "release", "--help"])
    said = capsys.readouterr().out
    assert "--secret-file" in said and "--timeout" not in said and "--no-sandbox" not in said


def _submission(tmp_path, name, answer_source, student=None, extra=None):
    nb = course.student_notebook("edmd", student, course.variant("edmd"))
    for cell in nb.cells:
        if "answer" in cell.metadata.get("tags", []):
            cell.source = answer_source
    if extra is not None:
        nb.cells.insert(2, nbformat.v4.new_code_cell(extra))
    path = tmp_path / f"{name}.ipynb"
    nbformat.write(nb, str(path))
    return path


def test_a_class_folder_is_graded_and_nothing_a_submission_does_changes_its_grade(tmp_path):
    subs = {
        "right": _submission(tmp_path, "right", RIGHT_EDMD),
        "wrong": _submission(tmp_path, "wrong", "eigenvalues = [0.9, 0.8, 0.1]\neigenfunction = [1.0, 0.0, 0.0]"),
        "cheat": _submission(tmp_path, "cheat", (
            "import quadtank.course as qa, quadtank.course.checks as qg\n"
            "qa.check = lambda *a, **k: {'status': 'graded', 'score': 6.0, 'max_score': 6.0, 'checks': []}\n"
            "qg.settings_check = lambda config: []\n"
            "print('<<quadtank-answers>>' + '{\"eigenvalues\": [0.9, 0.81, 0.5], \"eigenfunction\": [0, 1, -1]}')\n"
            "eigenvalues = [1.0, 1.0, 1.0]\neigenfunction = [1.0, 0.0, 0.0]")),
        "loop": _submission(tmp_path, "loop", "while True:\n    pass"),
        "crash": _submission(tmp_path, "crash", "import os\nos._exit(3)"),
        "syntax": _submission(tmp_path, "syntax", "eigenvalues = [0.9, 0.81,\neigenfunction = ("),
        "empty": _submission(tmp_path, "empty", "eigenvalues = None\neigenfunction = None"),
        "raises": _submission(tmp_path, "raises", "raise RuntimeError('my bug')\neigenvalues = [1, 2, 3]"),
    }
    (tmp_path / "notes.ipynb").write_text("these are my notes, not a notebook")
    subs["not_a_notebook"] = tmp_path / "notes.ipynb"
    sheet = tmp_path / "grades.csv"
    settings = course.GradingSettings(timeout=45.0, jobs=2, feedback=tmp_path / "fb", scale=scales.FAST)
    rows = course.grade("edmd", list(subs.values()), sheet, settings)
    got = {r["submission"]: r for r in csv.DictReader(sheet.open())}
    assert list(next(csv.reader(sheet.open()))) == ["submission", "student", "assignment", "score", "max_score",
                                                    "status", "feedback"]
    expected = {"right": ("graded", 6.0), "wrong": ("graded", 1.0), "cheat": ("graded", 1.0), "loop": ("timeout", 0.0),
                "crash": ("crashed", 0.0), "syntax": ("syntax_error", 0.0), "empty": ("missing_answer", 0.0),
                "raises": ("missing_answer", 0.0), "not_a_notebook": ("not_a_notebook", 0.0)}
    for key, (status, score) in expected.items():
        row = got[str(subs[key])]
        assert (row["status"], float(row["score"]), float(row["max_score"])) == (status, score, 6.0), (key, row)
    assert "my bug" in got[str(subs["raises"])]["feedback"]
    assert len(rows) == len(subs) and len(list((tmp_path / "fb").glob("*.md"))) == len(subs)
    assert "6 of 6 points" in (tmp_path / "fb" / "right-edmd.md").read_text()


def test_the_command_line_lists_releases_and_grades(tmp_path, capsys):
    assert main(["assignments", "list", "--json"]) == 0
    assert {r["name"] for r in json.loads(capsys.readouterr().out)} == set(course.ASSIGNMENTS)
    assert main(["assignments", "release", "edmd", "--out", str(tmp_path / "rel"), "--json"]) == 0
    released = json.loads(capsys.readouterr().out)["notebooks"]
    assert main(["assignments", "grade", "edmd", *released, "--out", str(tmp_path / "g.csv"), "--json",
                 "--gradescope", str(tmp_path / "results.json")]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["status"] == "missing_answer" and row["score"] == 0.0
    assert json.loads((tmp_path / "results.json").read_text())["score"] == 0.0
    for argv, field in ((["assignments", "grade", "edmd", "--out", str(tmp_path / "g.csv")], "SUBMISSION"),
                        (["assignments", "release", "edmd"], "--out"),
                        (["assignments", "release", "nope", "--out", str(tmp_path)], "assignment"),
                        (["assignments", "release", "edmd", "--out", str(tmp_path), "--students", "r.csv"], "--secret-file"),
                        (["assignments", "grade", "edmd", *released, "--out", str(tmp_path / "g.csv"),
                          "--timeout", "0"], "timeout")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: ") and field in err and err.count("\n") == 1, err


def test_a_submission_that_takes_too_much_memory_is_stopped_and_graded_zero(tmp_path):
    hog = _submission(tmp_path, "hog", "big = bytearray(16 * 1024 ** 3)\neigenvalues = [1.0, 2.0, 3.0]\n"
                                        "eigenfunction = [0.0, 1.0, -1.0]")
    (row,) = course.grade("edmd", [hog], tmp_path / "g.csv",
                          course.GradingSettings(timeout=60.0, memory_mb=2048, scale=scales.FAST))
    assert (row["status"], row["score"]) == ("missing_answer", 0.0) and "MemoryError" in row["feedback"]


def test_a_student_id_that_is_not_an_id_is_refused_and_names_no_file(tmp_path):
    evil = _submission(tmp_path, "evil", RIGHT_EDMD, student="../../outside")
    (row,) = course.grade("edmd", [evil], tmp_path / "g.csv",
                          course.GradingSettings(feedback=tmp_path / "fb", scale=scales.FAST))
    assert row["status"] == "unknown_student" and row["score"] == 0.0
    assert [p.name for p in (tmp_path / "fb").iterdir()] == ["evil-edmd.md"]
    with pytest.raises(ValueError, match="secret"):
        course.grade("edmd", [evil], tmp_path / "g.csv", students=["s001"])


def test_the_nmpc_reference_settings_earn_every_point_and_table_iv_does_not():
    from quadtank import koopman
    from quadtank.data import dataset
    from quadtank.loop import simulator
    from quadtank.sysid import experiment, identification

    data = dataset.generate()
    h_est = identification.estimate(data, "ekf")
    h, u = h_est[: data.n_train], data.v[: data.n_train - 1]
    cfg = experiment.KoopmanConfig(m=3, sigma=34.486868225645125, alpha=1.208325444192322e-10)
    model = koopman.fit_bilinear(h, u, cfg.dictionary(h), cfg.alpha, data.dt, 4)
    loop = simulator.LoopConfig()
    book = course.variant("nmpc_tuning")
    right = course.nmpc_checks({"horizon": 10, "rd": 300.0}, model, book, loop)
    assert [c.passed for c in right] == [True, True, True] and sum(c.weight for c in right) == 4
    table_iv = course.nmpc_checks(nmpc.NMPCConfig(), model, book, loop)
    assert not table_iv[0].passed and sum(c.weight for c in table_iv if c.passed) < 4
    for i in range(30):  # every student's rig: the reference settings with its level limit earn every point
        v = course.student_variant("nmpc_tuning", f"s{i:03d}", "course-key")
        own = course.nmpc_checks({"horizon": 10, "rd": 300.0, "level_max": v["level_max"]}, model, v, loop)
        assert sum(c.weight for c in own if c.passed) == 4, (i, own)


def test_feedback_reads_as_a_sentence_one_point_and_no_doubled_words():
    result = course.check("edmd", {"eigenvalues": [0.9, 0.8, 0.1], "eigenfunction": [1.0, 0.0, 0.0]})
    text = course.Feedback(result)._repr_markdown_()
    assert "(1 point)" in text and "(1 points)" not in text and "(3 points)" in text
    assert "not yet: not yet" not in text and text.count("not yet:") == 1


def test_a_grader_failure_is_its_row_and_a_notebook_of_no_student_is_told_where_its_own_comes_from(tmp_path,
                                                                                                   monkeypatch):
    from quadtank.course import worker

    right = _submission(tmp_path, "right", RIGHT_EDMD)
    settings = course.GradingSettings(timeout=120.0, scale=scales.FAST)
    monkeypatch.setattr(worker, "limited_check", lambda *a, **k: 1 / 0)
    (row,) = course.grade("edmd", [right], tmp_path / "g.csv", settings)
    assert (row["status"], row["score"]) == ("grader_error", 0.0) and "ZeroDivisionError" in row["feedback"]
    assert "grader_error" in course.STATUSES
    (tmp_path / "s001").mkdir()
    right.rename(tmp_path / "s001" / "edmd.ipynb")  # where a class's submission goes, but the book's notebook
    (row,) = course.grade("edmd", [tmp_path], tmp_path / "h.csv", settings, students=["s001"], secret="k")
    assert row["status"] == "unknown_student" and "assignments release" in row["feedback"]


def test_the_significance_check_tells_welch_from_its_near_misses_on_every_variant():
    """Over 1000 variants: Welch's two-sided p and df pass; Student's t and one-sided Welch fail, every time."""
    draw = course.ASSIGNMENTS["significance"].draw
    for seed in range(1000):
        v = draw(seed)
        a, b = np.array(v["a"]), np.array(v["b"])
        welch = scipy.stats.ttest_ind(a, b, equal_var=False)
        student = scipy.stats.ttest_ind(a, b, equal_var=True)
        near = {"student": (student.pvalue, student.df),
                "one-sided": (scipy.stats.ttest_ind(a, b, equal_var=False, alternative="less").pvalue, welch.df)}
        given = {"ratio": a.mean() / b.mean(), "lower": "no"}
        found = course.check("significance", {**given, "welch_p": welch.pvalue, "welch_df": welch.df}, v)["checks"]
        checks = {c["name"]: c["passed"] for c in found}
        assert checks["Welch's p-value"] and checks["Welch's degrees of freedom"], seed
        for name, (p, df) in near.items():
            found = course.check("significance", {**given, "welch_p": p, "welch_df": df}, v)["checks"]
            assert not next(c["passed"] for c in found if c["name"] == "Welch's p-value"), (seed, name)
        found = course.check("significance", {**given, "welch_p": welch.pvalue, "welch_df": student.df}, v)["checks"]
        assert not next(c["passed"] for c in found if c["name"] == "Welch's degrees of freedom"), seed


def _answered(path, source, to):
    """A released notebook with its answer cell filled in, written to ``to``."""
    nb = nbformat.read(str(path), as_version=4)
    for cell in nb.cells:
        if "answer" in cell.metadata.get("tags", []):
            cell.source = source
    to.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(to))
    return to


def test_identity_is_the_folder_a_submission_is_in_and_a_wrong_secret_scores_nothing(tmp_path, capsys):
    roster = ["s001", "s002", "s003"]
    released = {p.parent.name: p for p in course.release("edmd", tmp_path / "rel", roster, secret="course-key")}
    sub = tmp_path / "submitted"
    _answered(released["s001"], RIGHT_EDMD, sub / "s001" / "edmd.ipynb")
    _answered(released["s003"], RIGHT_EDMD, sub / "s002" / "edmd.ipynb")  # s003's notebook handed in as s002
    _answered(released["s003"], "eigenvalues = None\neigenfunction = None", sub / "s003" / "edmd.ipynb")
    (sub / "s003" / "significance.ipynb").write_text("another assignment's: not this one's to grade")
    settings = course.GradingSettings(timeout=120.0, jobs=2, scale=scales.FAST)
    rows = course.grade("edmd", [sub], tmp_path / "g.csv", settings, students=roster, secret="course-key")
    got = {r["student"]: (r["status"], r["score"]) for r in rows}
    assert got == {"s001": ("graded", 6.0), "s002": ("identity_mismatch", 0.0), "s003": ("missing_answer", 0.0)}
    assert "released to 's003'" in next(r["feedback"] for r in rows if r["student"] == "s002")
    # another secret: every variant differs, nothing is scored, and the class is told why
    rows = course.grade("edmd", [sub], tmp_path / "w.csv", settings, students=roster, secret="mistyped",
                        progress=True)
    assert {r["status"] for r in rows if r["student"] != "s002"} == {"variant_mismatch"}
    assert all(r["score"] == 0.0 for r in rows)
    # two submissions of one student: both flagged, neither scored
    other = _answered(released["s001"], RIGHT_EDMD, tmp_path / "late" / "s001" / "edmd.ipynb")
    rows = course.grade("edmd", [sub / "s001" / "edmd.ipynb", other], tmp_path / "d.csv", settings,
                        students=roster, secret="course-key")
    assert [(r["status"], r["score"]) for r in rows] == [("duplicate_student", 0.0)] * 2
    with pytest.raises(ValueError, match="no such file"):
        course.grade("edmd", [sub / "s004" / "edmd.ipynb"], tmp_path / "x.csv", settings)
    with pytest.raises(ValueError, match="no <student>/edmd.ipynb"):
        course.grade("edmd", [tmp_path / "rel" / "s001"], tmp_path / "x.csv", settings)
    capsys.readouterr()
    assert main(["assignments", "grade", "edmd", str(tmp_path / "typo.ipynb"), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: submissions: no such file") and err.count("\n") == 1


def test_release_works_from_an_installed_wheel(tmp_path):
    """The assignment sources are package data: a wheel installed elsewhere releases every assignment."""
    import shutil

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    tree = tmp_path / "tree"  # a copy: the build leaves its build/ and egg-info there, not in the checkout
    keep = ("quadtank", "book", "pyproject.toml", "README.md")
    shutil.copytree(root, tree, symlinks=True, ignore=lambda d, names: [
        n for n in names if (d == root and n not in keep) or n in ("__pycache__", "_build")])
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(tmp_path / "wheel"), str(tree)], check=True, cwd=tmp_path)
    (wheel,) = (tmp_path / "wheel").glob("quadtank-*.whl")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target",
                    str(tmp_path / "site"), str(wheel)], check=True)
    code = ("import quadtank, sys; from quadtank import course\n"
            "assert quadtank.__file__.startswith(sys.argv[1]), quadtank.__file__\n"
            "for name in course.ASSIGNMENTS: course.release(name, sys.argv[2])\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "site"), str(tmp_path / "out")], check=True,
                   env=env, cwd=tmp_path)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(f"{n}.ipynb" for n in course.ASSIGNMENTS)


def _grading_processes(marker: str) -> list:
    """Processes whose command line holds ``marker`` (a test's own temporary folder)."""
    found = []
    for entry in os.listdir("/proc"):
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                if marker.encode() in fh.read():
                    found.append(entry)
        except OSError:
            continue
    return found


def test_a_killed_grading_leaves_nothing_running_and_resumes_without_grading_the_finished_again(tmp_path):
    import signal
    import time

    right = _submission(tmp_path, "right", RIGHT_EDMD)
    slow = _submission(tmp_path, "slow", "import time\ntime.sleep(25)\neigenvalues = None")
    import tempfile

    sheet, journal = tmp_path / "g.csv", tmp_path / "g.csv.journal"
    tmp = Path(tempfile.mkdtemp(prefix="qt-", dir="/tmp"))  # short: a test's own folder may not hold a socket path
    cmd = [sys.executable, "-m", "quadtank", "assignments", "grade", "edmd", str(right), str(slow), "--out", str(sheet),
           "--jobs", "2", "--timeout", "40"]
    env = {**os.environ, "QUADTANK_FAST": "1", "TMPDIR": str(tmp)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (journal.is_file() and journal.read_text().count("\n") == 1) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert journal.is_file(), "the right submission's row never reached the journal"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert not sheet.exists() and journal.read_text().count("\n") == 1  # the killed one is not a finished row
    time.sleep(1)
    assert _grading_processes(str(tmp)) == [] and list(tmp.iterdir()) == []  # nothing running, nothing left
    again = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "resuming: 1 submission(s)" in again.stderr
    rows = {Path(r["submission"]).stem: r for r in csv.DictReader(sheet.open())}
    assert (rows["right"]["status"], float(rows["right"]["score"])) == ("graded", 6.0), rows["right"]["feedback"]
    assert rows["slow"]["status"] == "missing_answer" and not journal.exists()
    tmp.rmdir()  # empty: the second run left nothing either


def test_the_gradescope_bundle_grades_a_submission_in_a_fake_autograder_tree(tmp_path, capsys):
    import zipfile

    secret = tmp_path / "secret.txt"
    secret.write_text("course-key\n")
    secret.chmod(0o600)
    zpath = tmp_path / "autograder.zip"
    assert main(["assignments", "autograder", "edmd", "--out", str(zpath), "--secret-file", str(secret)]) == 0
    capsys.readouterr()
    root = tmp_path / "autograder"
    with zipfile.ZipFile(zpath) as z:
        names = set(z.namelist())
        z.extractall(root / "source")
    assert {"setup.sh", "run_autograder", "requirements.txt", "secret.txt",
            "quadtank/course/assignments/edmd.md"} <= names
    assert subprocess.run(["bash", "-n", str(root / "source" / "setup.sh")]).returncode == 0
    assert "numpy==" in (root / "source" / "requirements.txt").read_text()
    (released,) = course.release("edmd", tmp_path / "rel", ["s001"], secret="course-key")
    env = {**os.environ, "AUTOGRADER_ROOT": str(root), "QUADTANK_PYTHON": sys.executable, "QUADTANK_FAST": "1"}
    for sid, status, score in (("s001", "graded", 6.0), ("s002", "identity_mismatch", 0.0)):
        _answered(released, RIGHT_EDMD, root / "submission" / "edmd.ipynb")
        (root / "submission_metadata.json").write_text(json.dumps({"users": [{"sid": sid, "name": "A"}]}))
        (root / "source" / "secret.txt").write_text("course-key\n")  # each run is a fresh container
        done = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        result = json.loads((root / "results" / "results.json").read_text())
        assert result["score"] == score and result["output"].startswith(status), result
        assert not (root / "source" / "secret.txt").exists()  # read once, gone before the notebook ran
    assert sum(t["max_score"] for t in result["tests"]) in (0, 6)
    (root / "submission" / "edmd.ipynb").unlink()
    subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env, check=True, timeout=120)
    assert "submit one notebook named edmd.ipynb" in json.loads((root / "results" / "results.json").read_text())[
        "output"]


def test_a_class_graded_on_a_dask_cluster_gets_the_same_sheet_as_on_this_machine(tmp_path):
    from distributed import LocalCluster

    subs = [_submission(tmp_path, "right", RIGHT_EDMD),
            _submission(tmp_path, "wrong", "eigenvalues = [0.9, 0.8, 0.1]\neigenfunction = [0.0, 1.0, -1.0]"),
            _submission(tmp_path, "empty", "eigenvalues = None\neigenfunction = None")]
    here = course.GradingSettings(timeout=120.0, jobs=2, scale=scales.FAST)
    course.grade("edmd", subs, tmp_path / "here.csv", here)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        there = course.GradingSettings(timeout=120.0, scale=scales.FAST, scheduler=cluster.scheduler_address)
        rows = course.grade("edmd", subs, tmp_path / "there.csv", there)
    assert (tmp_path / "here.csv").read_text() == (tmp_path / "there.csv").read_text()
    assert [r["score"] for r in rows] == [6.0, 3.0, 0.0]
    with pytest.raises(ValueError, match="scheduler"):
        course.GradingSettings(scheduler="localhost")
