"""3.vi's end-to-end check runs the submission's Critic inside the repository's A2C.py: its own
edits of the given code (a hand-set Actor, a training loop that does nothing) count for nothing."""
import json
import os
import subprocess
import sys

from grader import layout, regions, source
from grader.commands import make_starter

REPO = layout.REPO_ROOT
A2C = "Problem_3/A2C.py"
REF = source.read(REPO / A2C)
TRAIN_DOES_NOTHING = "def train(*args, **kwargs):\n    return []\n\n\ndef _given_train("
# A hand-set policy (push towards where the pole falls) in place of the Actor's trained network.
HAND_SET_ACTOR = ("        self.nn.set_weights([w * 0 for w in self.nn.get_weights()])\n"
                  "        self.nn.layers[-1].bias.assign([-1., 1.])\n")


def edited(text: str) -> str:
    """The submission's edits of the given code: a train() that does nothing."""
    assert "def train(" in text
    return text.replace("def train(", TRAIN_DOES_NOTHING, 1)


def test_the_given_code_is_the_repositorys_and_the_critic_the_submissions():
    starter, _ = make_starter.strip_source(REF, A2C)
    text, origin, notes = regions.transplant(edited(starter), REF, "3.v", A2C)
    assert notes == [] and text == starter, "the given code must be the repository's, the regions the starter's"
    assert len(origin) == len(source.lines(text))
    assert "given" in origin and any(isinstance(o, int) for o in origin)
    text, _, _ = regions.transplant(edited(REF), REF, "3.v", A2C)
    assert text == REF


def test_a_helper_of_the_students_own_comes_along():
    sub = REF.replace("class Critic:", "HIDDEN = 64\n\n\ndef value_net(d):\n    return HIDDEN\n\n\nclass Critic:", 1)
    sub = sub.replace("            128, activation=\"relu\", name=\"critic_h1\",",
                      "            value_net(state_dim), activation=\"relu\", name=\"critic_h1\",", 1)
    assert sub.count("value_net(") == 2
    text, origin, notes = regions.transplant(edited(sub), REF, "3.v", A2C)
    assert notes == [] and "def value_net(d):" in text and "HIDDEN = 64" in text
    assert "return []" not in text                     # still the repository's train()
    compile(text, A2C, "exec")
    assert text.index("def value_net(d):") < text.index("if __name__ == \"__main__\":")  # bound before main() runs
    lines = source.lines(text)
    assert all(lines[i] == source.lines(sub)[o - 1] for i, o in enumerate(origin) if isinstance(o, int))


def test_a_helper_statement_that_rebinds_the_given_code_is_left_out():
    sub = REF.replace("class Critic:", "HIDDEN, train = 64, None\n\n\nclass Critic:", 1)
    sub = sub.replace("            128, activation=\"relu\", name=\"critic_h1\",",
                      "            HIDDEN, activation=\"relu\", name=\"critic_h1\",", 1)
    text, _, notes = regions.transplant(sub, REF, "3.v", A2C)
    assert text is not None and "HIDDEN, train" not in text and "HIDDEN" in notes[0]   # still the given code


def test_a_lost_region_runs_the_whole_file_and_says_why():
    sub = REF.replace("######### Your code starts here #########", "", 1)
    text, _, notes = regions.transplant(sub, REF, "3.v", A2C)
    assert text is None and notes and "whole file" in notes[0]


def test_a_hand_set_actor_and_an_idle_loop_do_not_pass_without_a_trained_critic(tmp_path):
    # The Critic's TD errors are zeros, so nothing trains it; the submission's own train() does
    # nothing and its Actor is hand-set. Run as handed in, the Actor alone would be judged.
    sub_text = REF.replace("td_error = reward + GAMMA * value_next - value",
                           "td_error = tf.zeros_like(reward) + 0. * (value_next + value)", 1)
    sub_text = sub_text.replace("loss = tf.reduce_mean(tf.square(td_error))",
                                "loss = tf.reduce_mean(0. * value)", 1)
    sub_text = edited(sub_text)
    anchor = "        self.optimizer = tf.keras.optimizers.Adam(.01, epsilon=1e-8)\n"
    assert anchor in sub_text
    sub_text = sub_text.replace(anchor, HAND_SET_ACTOR + anchor, 1)   # the first: the Actor's
    folder = tmp_path / "sub" / "Problem_3"
    folder.mkdir(parents=True)
    (folder / "A2C.py").write_text(sub_text)
    out = tmp_path / "results.json"
    args = [str(folder.parent), "--problems", "3", "--only", "test_short_training_runs_beat_a_random_policy",
            "--out", str(out), "--quiet"]
    if os.environ.get("KIT_SANDBOX_USER"):
        args += ["--run-as", os.environ["KIT_SANDBOX_USER"]]
    for p in (tmp_path, folder.parent, folder):
        os.chmod(p, 0o755)
    proc = subprocess.run([sys.executable, "-c", "import sys; from grader.commands import grade; "
                           "sys.exit(grade.main(sys.argv[1:]))", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=900, env={**os.environ, "PYTHONPATH": str(REPO)})
    doc = json.loads(out.read_text())
    tests = [t for t in doc["tests"] if t["name"].endswith("test_short_training_runs_beat_a_random_policy")]
    assert tests, (proc.returncode, proc.stderr[-2000:])
    assert tests[0]["outcome"] == "failed" and not tests[0].get("grader_error"), tests[0]
    assert "must train the Critic" in tests[0]["message"], tests[0]["message"]
