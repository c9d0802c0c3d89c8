"""Every lesson's text agrees with the run it sets up (issue 20): what a step says about the
contact (one-sided or two-sided), the gain set, the controller and the values of the gains, T
and μ is read from its text and compared with the settings its set-up gives (sim's own
settings, not the loader's change). A text that says "printed gains" runs gain_set = paper; a
text that speaks of lift-off runs a unilateral contact; "k_d = 100" in a step runs k_d = 100;
a setting written as code, "`position_error0 = 0.01`", is a value of one of the step's runs (a
sweep's runs are the step's too: each of its values).

No simulation runs here: the settings are the run model's, so this is fast.
"""

from __future__ import annotations

import math
import re
import unicodedata
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import pytest

from app.lessons.lesson import Lesson, Setup, Step, load_lesson, load_lessons
from sim.experiments import get_preset, with_overrides
from sim.spec import SETTINGS, RunSettings
from tests.lesson_files import one_step_lesson, write_lesson

LESSONS = load_lessons()

#: Words that say the tool can leave the surface: only a one-sided contact lets it.
LIFT_OFF = re.compile(
    r"lift(s|ing)? off|lift-off|leaves? the (surface|plate|sphere)|one-sided|unilateral", re.I
)
#: Words that say it cannot: the two-sided constraint of eq. (52).
TWO_SIDED = re.compile(r"two-sided|bilateral|cannot leave", re.I)
#: The gain set named in a text.
PRINTED_GAINS = re.compile(r"printed gains|gains (of Section [45](\.1)? )?as printed", re.I)
LAB_GAINS = re.compile(r"lab's (gains|gain set|set)\b|gains = lab|gain_set = \"lab\"", re.I)
#: A controller named in bold, as the lessons name the one a step runs.
CONTROLLER = re.compile(r"\*\*(paper|ref10|quat2|model_based)\*\*")

#: The symbols a text states values of, and the flat setting each one is.
SYMBOLS = {
    "k_d": "kd", "Λ_z": "lambda_z", "Λ_x": "lambda_x", "ξ₁": "xi1", "ξ₂": "xi2",
    "K_p": "Kp", "K_γ": "k_gamma", "K_β": "k_beta", "k_ε": "k_eps", "μ": "mu",
    "k_x": "mb_kx", "k_v": "mb_kv", "k_xi": "mb_kxi", "k_f": "mb_kf", "k_i": "mb_ki",
}  # fmt: skip
NUMBER = r"(-?\d+(?:\.\d+)?(?:e-?\d+)?)"
SUPERSCRIPT = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")
#: "5·10⁵" and "10⁴" as a reader reads them: 5e5, 1e4.
POWER = re.compile(r"(?:(\d+(?:\.\d+)?)\s?·\s?)?\b10([⁰¹²³⁴⁵⁶⁷⁸⁹⁻]+)")
#: "k_d = 100", "Λ_x = 11000", "K_γ = K_β = 0" (each name before the value), "T = 0.1 ms".
NAMES = "|".join(re.escape(s) for s in sorted(SYMBOLS, key=len, reverse=True))  # k_xi first
STATED = re.compile(r"((?:(?:" + NAMES + r")\s*=\s*)+)" + NUMBER)
PERIOD = re.compile(r"\bT\s*=\s*" + NUMBER + r"\s*(ms|s)\b")
#: A value the text gives for something else than this step's run: "k_d T = 50" (a product),
#: "(the paper's ...)". Stated values inside these are not read.
ELSEWHERE = re.compile(r"k_d T = [\d.]+|k T [^.]*")
#: A setting of sim.spec.SETTINGS written as code with a number: "`position_error0 = 0.01`".
CODE_SETTING = re.compile(r"`([a-z_0-9]+) = " + NUMBER + "`")


#: TeX (lessons/README.md: formulas between dollars) read as the Unicode the rules look for.
TEX = (("$", ""), ("\\Lambda_z", "Λ_z"), ("\\Lambda_x", "Λ_x"), ("\\xi_1", "ξ₁"),
       ("\\xi_2", "ξ₂"), ("K_\\gamma", "K_γ"), ("K_\\beta", "K_β"), ("k_\\varepsilon", "k_ε"),
       ("k_\\epsilon", "k_ε"), ("\\mu", "μ"), ("{", ""), ("}", ""), ("\\,", " "))  # fmt: skip


def _powers(text: str) -> str:
    return POWER.sub(lambda m: f"{m.group(1) or 1}e{m.group(2).translate(SUPERSCRIPT)}", text)


@dataclass(frozen=True)
class Claim:
    name: str  # the flat setting
    value: float
    text: str  # as written


def stated_values(text: str) -> list[Claim]:
    """The values a text states for the settings of SYMBOLS and for T."""
    for tex, uni in TEX:
        text = text.replace(tex, uni)
    text = re.sub(r"\s*\\cdot\s*10\^(-?\d+)", r"e\1", text)  # 5 \cdot 10^5
    text = _powers(ELSEWHERE.sub(" ", text))
    out = []
    for m in STATED.finditer(text):
        names = re.findall(NAMES, m.group(1))
        out += [Claim(SYMBOLS[n], float(m.group(2)), m.group(0)) for n in names]
    for m in PERIOD.finditer(text):
        scale = 1e-3 if m.group(2) == "ms" else 1.0
        out.append(Claim("T", float(m.group(1)) * scale, m.group(0)))
    for m in CODE_SETTING.finditer(text):
        if m.group(1) in SETTINGS:
            out.append(Claim(m.group(1), float(m.group(2)), m.group(0)))
    return out


def step_text(step: Step) -> str:
    """What a student reads of a step: its title, text, question and checkpoint labels."""
    parts = [step.title, step.text, *(c.label for c in step.checkpoints)]
    if step.predict is not None:
        parts += [step.predict.question, *step.predict.choices]
    return "\n".join(parts)


def _values(s: RunSettings, name: str) -> list[float]:
    value = SETTINGS[name].get(s)
    if value is None:
        return []
    return [float(v) for v in value] if isinstance(value, tuple) else [float(value)]


def runs_of(step: Step) -> list[RunSettings]:
    """The settings a step's run has in force at some time: its set-up's, each of its
    schedule's events, its negative control's (whose text is the step's too), and each run of
    its sweep (and of the negative control's sweep)."""
    out = []
    for setup in (step.setup, step.negative.setup if step.negative else None):
        if isinstance(setup, Setup):
            s = setup.settings()
            out.append(s)
            out += [setup.settings_at(e.t) for e in s.schedule]
            if step.sweep is not None:
                values = {*step.sweep.values, *(step.sweep.negative_values or ())}
                out += [with_overrides(s, {step.sweep.setting: v}) for v in sorted(values)]
    return out


def contradictions(lesson: Lesson) -> list[str]:
    """Every statement of a lesson's step texts that its runs contradict."""
    problems = []
    for step in lesson.steps:
        if step.setup is None:
            continue
        where = f"{lesson.id}/{step.id}"
        text = step_text(step)
        s = step.setup.settings()
        if LIFT_OFF.search(text) and s.contact != "unilateral":
            problems.append(f"{where}: speaks of lift-off, runs a {s.contact} contact")
        if TWO_SIDED.search(text) and s.contact != "bilateral":
            problems.append(f"{where}: speaks of a two-sided contact, runs {s.contact}")
        if PRINTED_GAINS.search(text) and not LAB_GAINS.search(text):
            runs = [r for r in runs_of(step) if r.gain_set == "paper"]
            if not runs:
                problems.append(f"{where}: says printed gains, runs gain_set = {s.gain_set}")
        if LAB_GAINS.search(text) and not PRINTED_GAINS.search(text) and s.gain_set != "lab":
            problems.append(f"{where}: says the lab's gains, runs gain_set = {s.gain_set}")
        named = set(CONTROLLER.findall(text))
        if named and s.controller not in named:
            problems.append(f"{where}: names controller {sorted(named)}, runs {s.controller}")
        runs = runs_of(step)
        for claim in stated_values(step.text):
            found = [v for r in runs for v in _values(r, claim.name)]
            if not any(math.isclose(v, claim.value, rel_tol=1e-9) for v in found):
                problems.append(
                    f"{where}: says {claim.text!r}, runs {claim.name} = "
                    f"{sorted(set(found)) or 'nothing'}"
                )
    if LIFT_OFF.search(lesson.body):
        if not any(st.setup and st.setup.settings().contact == "unilateral" for st in lesson.steps):
            problems.append(f"{lesson.id}: its recap speaks of lift-off, no step is one-sided")
    return problems


@pytest.mark.parametrize("lesson_id", list(LESSONS))
def test_the_lesson_text_agrees_with_its_runs(lesson_id: str) -> None:
    assert contradictions(LESSONS[lesson_id]) == []


def test_the_reader_finds_what_a_text_states() -> None:
    claims = stated_values("Set k_d = Λ_z = 5000, K_γ = 1.5 and k_x = 10⁴ 1/s², T = 0.1 ms.")
    assert {(c.name, c.value) for c in claims} == {
        ("kd", 5000.0), ("lambda_z", 5000.0), ("k_gamma", 1.5), ("mb_kx", 1e4), ("T", 1e-4)
    }  # fmt: skip
    assert stated_values("k_d T = 50: the observer's gain times T") == []
    tex = stated_values(r"$k_\varepsilon = 5$ and $\Lambda_x = 11000$, $k_{xi} = 5 \cdot 10^5$")
    assert {(c.name, c.value) for c in tex} == {
        ("k_eps", 5.0),
        ("lambda_x", 11000.0),
        ("mb_kxi", 5e5),
    }


GOOD = one_step_lesson("TEXT", "SETUP")  # TEXT and SETUP: replaced by each test


@pytest.mark.parametrize(
    ("text", "wrong", "right", "found"),
    [
        ("the tool lifts off", 'preset = "sec5"', 'preset = "exp2"', "a bilateral contact"),
        ("the printed gains", 'preset = "exp2"\ngain_set = "lab"', 'preset = "exp2"',
         "says printed gains"),
        ("the lab's gains", 'preset = "exp2"', 'preset = "exp2"\ngain_set = "lab"',
         "says the lab's gains"),
        ("controller **ref10**", 'preset = "exp2"', 'preset = "exp2"\ncontroller = "ref10"',
         "names controller ['ref10']"),
        ("k_d = 500 now", 'preset = "exp2"', 'preset = "exp2"\n[steps.setup.gains]\nkd = 500',
         "says 'k_d = 500', runs kd = [100.0]"),
        ("at T = 1 ms", 'preset = "exp2"', 'preset = "exp2"\nT = 0.001',
         "says 'T = 1 ms', runs T = [0.01]"),
        ("`position_error0 = 0.02` off", 'preset = "exp2"\nposition_error0 = 0.01',
         'preset = "exp2"\nposition_error0 = 0.02', "runs position_error0 = [0.01]"),
        ("μ = 1.1 stops", 'preset = "exp2"\nfriction = "coulomb"\nmu = 1.2\n[steps.sweep]\n'
         'setting = "mu"\nvalues = [0.3, 1.2]\nmetric = "diverged"',
         'preset = "exp2"\nfriction = "coulomb"\nmu = 1.2\n[steps.sweep]\nsetting = "mu"\n'
         'values = [0.3, 1.1]\nmetric = "diverged"', "says 'μ = 1.1', runs mu = [0.3, 1.2]"),
    ],
)  # fmt: skip
def test_a_text_that_contradicts_its_run_is_found(
    tmp_path: Path, text: str, wrong: str, right: str, found: str
) -> None:
    """Each rule fails a lesson whose text says what its run does not do, and only then."""
    path = write_lesson(tmp_path, GOOD.replace("TEXT", text).replace("SETUP", wrong))
    problems = contradictions(load_lesson(path))
    assert any(found in p for p in problems), problems
    path.write_text(GOOD.replace("TEXT", text).replace("SETUP", right))
    assert contradictions(load_lesson(path)) == []


def test_the_section4_presets_are_one_sided_and_section5_two_sided() -> None:
    """The rule the lift-off check relies on (sim/experiments.py)."""
    assert {get_preset(n).contact for n in ("exp1", "exp2", "exp3", "exp4", "exp5")} == {
        "unilateral"
    }
    assert get_preset("sec5").contact == "bilateral"


# --- quotations of the paper: verbatim, with the right section --------------------------------
PAPER = Path(__file__).resolve().parents[1] / "docs" / "paper.txt"
SEED = Path("/work/shared/seed/000_1725034e51caec7b.txt")
#: A quotation with its source right after it: "..." (Section 5, Remark 5.1.), "..." (Summary.)
QUOTED = re.compile(r'"([^"]{20,}?)"\s*\((Section [\d.]+|Summary|Appendix [A-Z])[^)]*\)')
#: The paper's headings: "## 1. Introduction", "#### 4.2. Testing ...", "**6. Conclusions**",
#: "**Appendix B: ...**" and the Summary.
HEADING = re.compile(r"^\s*(?:#+\s*|\*\*)(?:(\d+(?:\.\d+)?)\.\s|(SUMMARY)|(Appendix [A-Z]))", re.M)


def normalised(text: str) -> str:
    """Letters and digits only, the paper's LaTeX and the lessons' Unicode read alike."""
    text = re.sub(r"\\(mathbf|boldsymbol|mathrm)", "", text)
    text = re.sub(r"\\(xi|gamma|beta|lambda|varepsilon|epsilon|pm)", r"\1", text)
    for a, b in (("ξ", "xi"), ("Λ", "A"), ("λ", "lambda"), ("±", "pm"), ("–", "-"), ("’", "'")):
        text = text.replace(a, b)
    text = unicodedata.normalize("NFKD", text)
    return re.sub(r"[^a-z0-9]", "", text.lower())


def paper_text() -> str | None:
    for path in (PAPER, SEED):
        if path.is_file():
            return path.read_text(encoding="utf-8")
    return None


def paper_sections(paper: str) -> list[tuple[str, str]]:
    """(section, its normalised text) in the paper's order: '1', '4.1', 'Summary', ..."""
    marks = [(m.start(), m.group(1) or ("Summary" if m.group(2) else m.group(3)))
             for m in HEADING.finditer(paper)]  # fmt: skip
    marks = [(0, "Summary"), *marks, (len(paper), "")]
    return [(name, normalised(paper[a:b])) for (a, name), (b, _) in pairwise(marks)]


def quotation_problems(lesson: Lesson, paper: str) -> list[str]:
    """Each quotation "..." (Section X ...) of a lesson that is not, verbatim, in section X."""
    sections = paper_sections(paper)
    texts = [lesson.body, *(s.text for s in lesson.steps)]
    texts += [s.predict.explain for s in lesson.steps if s.predict is not None]
    problems = []
    for text in texts:
        for m in QUOTED.finditer(" ".join(text.split())):
            quote, cited = m.group(1), m.group(2).removeprefix("Section ")
            for part in (p for p in re.split(r"\[\.\.\.\]", quote) if normalised(p)):
                found = [name for name, flat in sections if normalised(part) in flat]
                if not found:
                    problems.append(f"{lesson.id}: not in the paper: {part.strip()!r}")
                elif not any(n.startswith(cited) or cited.startswith(n) for n in found):
                    problems.append(
                        f"{lesson.id}: {part.strip()[:50]!r} is in {found}, not {cited}"
                    )
    return problems


@pytest.mark.parametrize("lesson_id", list(LESSONS))
def test_every_quotation_of_the_paper_is_verbatim_with_its_section(lesson_id: str) -> None:
    paper = paper_text()
    if paper is None:
        pytest.skip("the paper's text is not on this machine")
    assert quotation_problems(LESSONS[lesson_id], paper) == []


@pytest.mark.parametrize(
    ("quote", "found"),
    [
        ('"Only then the integral term should be included to achieve exact tracking." '
         "(Section 5, Remark 5.1.)", None),
        ('"Only then the integral term should be included to achieve exact tracking." '
         "(Section 4.1.)", "is in ['5'], not 4.1"),
        ('"Only then the integral gains should be included to achieve exact tracking." '
         "(Section 5.)", "not in the paper"),
    ],
)  # fmt: skip
def test_a_misquotation_is_found(tmp_path: Path, quote: str, found: str | None) -> None:
    paper = paper_text()
    if paper is None:
        pytest.skip("the paper's text is not on this machine")
    path = write_lesson(
        tmp_path,
        GOOD.replace("TEXT", quote.replace('"', '\\"')).replace("SETUP", 'preset = "exp2"'),
    )
    problems = quotation_problems(load_lesson(path), paper)
    assert (problems == []) if found is None else any(found in p for p in problems), problems
