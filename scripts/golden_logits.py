"""Writes tests/fixtures/golden-logits.json: the logits of the PyTorch network
(scripts/himap_net.py) for a fixture model and fixed inputs at views 9 and 11.
The Rust network must reproduce them (tests/golden_logits.rs), which pins the
flatten order, the concat order and the LSTM gate order.

    LD_LIBRARY_PATH=$(scripts/torch-cpu-shim.sh) .venv/bin/python \
        scripts/golden_logits.py tests/fixtures/random-h32-v11.safetensors tests/fixtures/golden-logits.json

The cost-to-go fixture (eight input channels; the model from
`himap init-model --hidden 32 --view 11 --observation cost-to-go --seed 5`):

    LD_LIBRARY_PATH=$(scripts/torch-cpu-shim.sh) .venv/bin/python scripts/golden_logits.py \
        tests/fixtures/random-h32-v11-cost-to-go.safetensors tests/fixtures/golden-logits-cost-to-go.json

(setup of the venv: see the header of scripts/himap_net.py)
"""
import json
import sys

# himap_net first: it sets lazy binding before torch loads.
from himap_net import CHANNELS, fixed_inputs, load_model
import torch  # noqa: E402


def main():
    model_path, out_path = sys.argv[1], sys.argv[2]
    net, info = load_model(model_path)
    observation = info.get("observation", "paper")
    channels = CHANNELS[observation]
    cases = []
    for view, batch, seed in [(9, 5, 1), (11, 5, 2)]:
        maps, vec = fixed_inputs(batch, view, seed, channels)
        with torch.no_grad():
            logits = net(torch.tensor(maps).reshape(batch, channels, view, view), torch.tensor(vec).reshape(batch, 3))
        cases.append({"view": view, "batch": batch, "observation": observation, "maps": maps, "vectors": vec,
                      "logits": [float(x) for x in logits.flatten()]})
    with open(out_path, "w") as f:
        json.dump({"model": model_path, "model_id": info["model_id"], "torch": torch.__version__, "cases": cases}, f)
    print(f"wrote {out_path}: {len(cases)} cases")


if __name__ == "__main__":
    main()
