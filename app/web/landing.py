"""The landing page at /: what ForceLab is and how to run a first lesson without reading code."""

from __future__ import annotations

import html

from sim.experiments import PRESETS

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 52rem; margin: 2rem auto; padding: 0 1rem;
       line-height: 1.5; color: #1d2330; }
h1 { margin-bottom: 0.2rem; } .sub { color: #555; margin-top: 0; }
a.button { display: inline-block; background: #28509f; color: white; padding: 0.6rem 1.2rem;
           border-radius: 6px; text-decoration: none; font-weight: 600; margin: 0.5rem 0; }
code { background: #f1f3f6; padding: 0.05rem 0.3rem; border-radius: 3px; }
table { border-collapse: collapse; } td, th { padding: 0.2rem 0.6rem; text-align: left;
        border-bottom: 1px solid #e3e6ea; vertical-align: top; }
ol li { margin-bottom: 0.5rem; } .note { color: #555; font-size: 0.95rem; }
"""


def landing_page(lecture: bool = False) -> str:
    """The page at /; `lecture`: the server shares one run (forcelab serve --lecture)."""
    rows = "\n".join(
        f"<tr><td><code>{p.name}</code></td><td>{html.escape(p.title)}</td>"
        f"<td>{html.escape(p.section)}</td><td>T = {p.T * 1e3:g} ms, {p.duration:g} s</td></tr>"
        for p in PRESETS.values()
    )
    sessions = (
        "This server runs a lecture: every browser shows the one run the teacher controls; "
        "replays and comparisons of stored runs are your own, and <b>Branch</b> (top of the "
        "panel) copies the shared run as it is into a sandbox of your own."
        if lecture
        else "Each browser tab has its own simulation; closing the tab ends it."
    )
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>ForceLab</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_STYLE}</style></head>
<body>
<h1>ForceLab</h1>
<p class="sub">A teaching lab for <em>Robot force control without dynamic model: theory and
experiments</em>: the CRS A465 arm presses a tool on a surface while the paper's model-free
force/position control-observer runs live. Change its gains, the surface and the friction while
the loop runs and watch the contact force and the errors.</p>

<p><a class="button" href="/lab/">Open the lab</a></p>

<h2>Your first session (10 minutes)</h2>
<ol>
<li><b>Run Experiment 1.</b> Open the lab. The preset <code>exp1</code> is loaded: the finger
tool on the 45-degree plate. Press <b>Play</b> in the <b>Run</b> panel. The tool moves from A
to B, then around a circle; the status line shows the simulated time t and the achieved
<em>real-time factor</em>; the plots in <b>Live traces</b> show the measured force
&lambda; against the desired &lambda;<sub>d</sub>, the force error and the tracking errors.
The red arrow at the tool is the measured force, the green one the desired force.</li>
<li><b>Inject friction mid-run.</b> While it runs, open <b>Friction</b> and choose a
<b>Contact friction</b> model (e.g. <code>coulomb</code>): it acts from the next sample. Then
type a new <b>mu</b> (or joint friction, or a <b>perturbation</b> amplitude) and press
<b>Enter</b> or <b>Inject</b>. Every change is listed with its time under
<b>Events of this run</b>. Watch &Delta;&lambda; and &Delta;x react, and the controller
bring them back. <b>Pause</b>, <b>Step</b> (one sample) and <b>Reset</b> (t = 0, settings
kept) work at any time.</li>
<li><b>Switch to the sphere and run Section 5.</b> In <b>Surface</b> choose
<code>sphere</code> (the run restarts on a path over the sphere of eq. 47), or load the preset
<code>sec5</code> in <b>Run</b>: the simulation of Section 5 at T = 0.1 ms with a desired force
going from 200 N down to 10 N. Press <b>Play</b>. At T = 0.1 ms the loop computes 10 000
samples per simulated second; the real-time factor in the status line says whether the server
keeps up (1.0 when it does, below 1 when the machine is busy).</li>
<li><b>Tune.</b> <b>Gains</b> has every gain of Section 3 as a slider over log10 of its value,
grouped observer / position / force / orientation / integral, each with the equation it
appears in (hover a label); the box under a slider takes an exact value (type it, press
Enter). A value the stability analysis does
not allow is refused with the rule, and the gain in force is kept.</li>
<li><b>Keep the result.</b> <b>Save run</b> stores the run so far; its trace (CSV) and figures
(PNG) are then linked in the panel.</li>
</ol>
<p class="note">If a run leaves the region where the paper's analysis holds (the tool leaves the
surface, the friction is too large for a consistent contact force, the arm nears a
singularity), the lab stops it and says why, at which time: <b>Reset</b> or <b>Play</b>
starts it again. Camera buttons give an overview and a close-up of the contact. {sessions}</p>
<p class="note"><b>Teachers:</b> once the lab page has the teacher token, the
<a href="/class">class view</a> (another tab, or the projector) lists every connected page: the
name typed in the Lesson folder, the lesson step, the checkpoints met, the prediction and the
written answer, and the latest run, which opens as a comparison in the teacher's lab.</p>

<h2>The presets</h2>
<table><tr><th>name</th><th>what</th><th>paper</th><th>sampling</th></tr>
{rows}
</table>
<p class="note">Where the paper gives no number (points A and B, the circle, the sphere paths,
the desired force of Section 4) the value is this lab's choice; see
<code>sim/experiments.py</code>.</p>

<h2>Headless runs and the API</h2>
<p>The same loop runs without a browser: <a href="/docs">/docs</a> documents the API. Start a
run with</p>
<pre><code>curl -X POST {{HOST}}/api/runs -H 'content-type: application/json' \\
  -d '{{"preset": "exp1", "controller": "paper",
       "set": {{"xi2": 0.001, "duration": 2.0}}}}'</code></pre>
<p>then follow <code>/api/runs/&lt;id&gt;</code>, download
<code>/api/runs/&lt;id&gt;/trace.csv</code>
and figures such as <code>/api/runs/&lt;id&gt;/figures/force.png</code>. From the shell:
<code>./forcelab run exp1 --set xi2=0.001 --out out/exp1</code>.</p>
</body></html>
"""
