"""Turn the kept member checkpoints at the chosen env steps into snapshots/policy-<n>.pt
(the best.pt format the study scores on the broad suites). The run started before
`train.snapshot_interval` existed; this is a format conversion of the policy it trained."""
import json
import sys
from pathlib import Path

from scenaug.common.config.sections import load_config
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.learner.selection import policy_checkpoint

root = Path(sys.argv[1])
steps = [int(s) for s in sys.argv[2].split(",")]
for member in sorted(root.glob("runs/*/seed-*")):
    cfg = load_config(member / "config.toml")
    records = {int(r["env_steps"]): r for r in map(json.loads, (member / "eval.jsonl").read_text().splitlines())}
    for n in steps:
        src = member / "snapshots" / f"checkpoint-{n}.pt"
        if not src.is_file():
            final = load_checkpoint(member / "checkpoint.pt")
            if int(final["env_steps"]) != n:
                print(f"{member}: no checkpoint at {n}"); continue
            state = final
        else:
            state = load_checkpoint(src)
        assert int(state["env_steps"]) == n, (src, state["env_steps"])
        rec = records[n]
        out = member / "snapshots" / f"policy-{n}.pt"
        save_checkpoint(out, policy_checkpoint(
            cfg, state["policy"], policy_version=int(rec["updates"]), env_steps=n,
            validation_scores=rec["validation_scores"], test_scores=rec["scores"],
            learner_updates=int(rec["updates"]), wall_time=float(rec["wall_time"])))
        print(f"wrote {out}")
