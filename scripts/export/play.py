#!/usr/bin/env python3
"""Checks a `deepga export` in PyTorch and plays it with ale-py.

  deepga export models/frostbite-small-standard.json --out results/std
  <venv>/bin/python scripts/export/play.py results/std --episodes 30 --scores results/std.scores.json

STEM is what `deepga export --out` was given (STEM.json and STEM.safetensors; a path
ending in .json or .safetensors works too). The venv is the comparison loop's:
`bash scripts/alternative/setup.sh` makes it and prints its python (torch 2.13, ale-py
0.12.1, safetensors).

1. Rebuilds the network from STEM.safetensors and the architecture in STEM.json (Large or
   Small, every recurrent variant deepga exports, TF SAME padding).
2. Reference check: the export's reference observation through the PyTorch network must
   give deepga's logits to within 1e-4 relative to the largest: the largest absolute
   difference over the outputs at most 1e-4 x the largest |deepga logit| (both printed),
   and the same argmax. Failing it is exit code 1.
3. Atari exports: rebuilds the observation pipeline from the JSON (its `env` section:
   game, action set, frameskip, reset protocol, preprocessing; anything this script does
   not implement is refused), replays the reference episode's reset and steps and
   compares its own observation with the reference input (printed; more than 1e-6 apart
   is exit code 1).
4. Plays --episodes episodes (default 30) under the thesis protocol (no sticky actions,
   the reset of the JSON, its evaluation frame cap) and prints each score and the mean.
   Episode e's reset plays the no-op count of `deepga eval`'s episode e (the JSON's
   `evaluation.noops`, 30 of them), so the episodes are those of `deepga eval`; --noops
   gives other counts; episodes past the list draw theirs from --seed.

Errors: one line on stderr, exit code 2.
"""
import os

# One thread, as deepga's workers, before numpy and torch start their thread pools.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import base64  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402

FORMAT = "deepga-export-v3"
TOLERANCE = 1e-4  # reference logits: max |torch - deepga| <= TOLERANCE * max |deepga|
OBS_TOLERANCE = 1e-6  # reference observation: max |play.py's - deepga's|
SETUP_HINT = "run bash scripts/alternative/setup.sh and use the python it prints"
STRIDES = {"small": [4, 2], "large": [4, 2, 1]}
VARIANTS = ("none", "thesis", "released", "iotas", "iotas-linear", "evolvable")
# The preprocessing this script implements (the JSON's `env.preprocessing` tokens).
PREPROCESSING = {
    "screen": "ale-grayscale",
    "capture": "last-2-frames",
    "pool": "max",
    "resize": "bilinear-half-pixel-clamped",
    "scale": "1/255",
    "stack_order": "oldest-first",
    "stack_at_reset": "zeros",
}


def fail(message, code=2):
    """One line on stderr, then exit."""
    print("play.py: error: " + " ".join(str(message).split()), file=sys.stderr)
    sys.exit(code)


class Parser(argparse.ArgumentParser):
    def error(self, message):
        fail(f"{message} (usage: play.py STEM [--episodes N] [--noops 3,17,...] [--scores FILE])")


try:
    import numpy as np
    import torch
    import torch.nn.functional as F
    from safetensors.torch import load_file
except ImportError as e:
    fail(f"cannot import {e.name or e}: {SETUP_HINT}")


def same_pad(size, k, stride):
    """TF SAME: (before, after) padding, the extra one after."""
    out = math.ceil(size / stride)
    total = max((out - 1) * stride + k - size, 0)
    return total // 2, total - total // 2


class Net:
    """deepga's network on the exported tensors: conv1 + ReLU, the recurrent layer,
    conv2 (+ conv3 for Large) with ReLU, fc + ReLU, out. As deepga, an even SAME
    padding goes into the convolution and an uneven one through F.pad first."""

    def __init__(self, desc, weights, seed):
        net = desc.get("net") or {}
        self.arch = net.get("arch")
        if self.arch not in STRIDES:
            fail(f"net.arch {self.arch!r} is not small or large: re-export with this deepga")
        self.variant = net.get("recurrent", "none")
        if self.variant not in VARIANTS:
            fail(f"recurrent variant {self.variant!r} is not one of {', '.join(VARIANTS)}: this play.py is older than the export")
        self.iters = net.get("recurrent_iters")
        self.dropout = float(net.get("recurrent_dropout") or 0.0)
        self.W = weights
        names = dict((n, tuple(s)) for n, s in desc["tensors"])
        for n, shape in names.items():
            if n not in weights:
                fail(f"the safetensors file has no tensor {n}: export again")
            if tuple(weights[n].shape) != shape:
                fail(f"{n} has shape {tuple(weights[n].shape)}, the JSON says {shape}")
        self.convs = []
        for i, stride in enumerate(STRIDES[self.arch]):
            w = weights[f"conv{i + 1}.weight"]
            self.convs.append((w, weights[f"conv{i + 1}.bias"], w.shape[-1], stride))
        if self.variant != "none" and not self.iters:
            fail("the JSON has a recurrent layer without recurrent_iters")
        self.gen = torch.Generator().manual_seed(seed)

    @staticmethod
    def conv(x, w, b, k, stride):
        (t, bo), (le, r) = same_pad(x.shape[-2], k, stride), same_pad(x.shape[-1], k, stride)
        if t == bo and le == r:
            return F.relu(F.conv2d(x, w, b, stride=stride, padding=(t, le)))
        return F.relu(F.conv2d(F.pad(x, (le, r, t, bo)), w, b, stride=stride))

    def recurrent(self, o, dropout):
        W, K, v = self.W, self.iters, self.variant
        if v == "thesis":
            p = o
            for _ in range(K):
                p = F.relu(o + F.conv2d(p, W["recurrent.weight"], padding=1, groups=o.shape[1]))
            return p

        def conv(r):
            return F.conv2d(r, W["recurrent.weight"], padding=1)

        if v == "released":
            r = o
            for _ in range(K):
                r = r + conv(r)
            return F.relu(r)
        if v in ("iotas", "iotas-linear"):
            t = o * W["recurrent.multiplier"].view(1, -1, 1, 1)
            r = o
            for _ in range(K):
                r = conv(r) + t
                if v == "iotas":
                    r = F.relu(r)
            return F.relu(r)
        # evolvable: n[c] = min(round_half_even(|g[c] * K|), K), zeroed with probability
        # `dropout` per feature and forward pass.
        n = torch.round(torch.abs(W["recurrent.gate"][0] * K)).clamp(max=K)
        if dropout > 0:
            n = n * (torch.rand(n.shape, generator=self.gen) >= dropout)
        r = o
        for i in range(K):
            a = (n > i).to(o.dtype)
            if a.sum() == 0:
                break
            r = r + a.view(1, -1, 1, 1) * conv(r)
        return F.relu(r)

    @torch.no_grad()
    def __call__(self, x, dropout=None):
        """Outputs for x ([N, C, H, W] float32); dropout None: the JSON's."""
        h = self.conv(x, *self.convs[0])
        if self.variant != "none":
            h = self.recurrent(h, self.dropout if dropout is None else dropout)
        for c in self.convs[1:]:
            h = self.conv(h, *c)
        h = F.relu(F.linear(h.flatten(1), self.W["fc.weight"], self.W["fc.bias"]))
        return F.linear(h, self.W["out.weight"], self.W["out.bias"])


def greedy(y):
    """deepga's action: argmax, lowest index on ties, NaN never wins."""
    y = torch.nan_to_num(y[0], nan=-math.inf)
    return int(torch.argmax(y))


class Atari:
    """The observation pipeline of the JSON's `env` section on ale_py.ALEInterface."""

    def __init__(self, env, frame_cap):
        import ale_py
        from ale_py import roms

        self.ale_py = ale_py
        for key, want in PREPROCESSING.items():
            got = env["preprocessing"].get(key)
            if got != want:
                fail(f"env.preprocessing.{key} is {got!r}; this play.py implements {want!r} only")
        ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
        game = env["game"]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ale_py warns, then returns None
                rom = roms.get_rom_path(game)
        except Exception:
            rom = None
        if rom is None:
            fail(f"no ROM {game!r} in ale_py {ale_py.__version__}: {SETUP_HINT}")
        with open(rom, "rb") as f:
            md5 = hashlib.md5(f.read()).hexdigest()
        if md5 != env["rom_md5"]:
            fail(f"ale_py's ROM {rom} has md5 {md5}, the export's game had {env['rom_md5']}: use the ROM deepga was given")
        if ale_py.__version__ != env.get("ale_version"):
            print(f"play.py: warning: ale_py {ale_py.__version__}, the export was made with ALE {env.get('ale_version')}", file=sys.stderr)
        ale = ale_py.ALEInterface()
        settings = env["ale_settings"]
        ale.setInt("random_seed", int(settings["random_seed"]))
        ale.setInt("frame_skip", int(settings["frame_skip"]))
        ale.setFloat("repeat_action_probability", float(settings["repeat_action_probability"]))
        ale.setInt("max_num_frames_per_episode", int(settings["max_num_frames_per_episode"]))
        ale.setBool("color_averaging", bool(settings["color_averaging"]))
        ale.loadROM(rom)
        self.ale = ale
        minimal = [int(a.value) for a in ale.getMinimalActionSet()]
        if minimal != list(env["actions"]):
            fail(f"ale_py's minimal action set of {game} is {minimal}, the export's {env['actions']}")
        self.actions = [ale_py.Action(a) for a in env["actions"]]
        # Every episode starts from the state after the first reset_game (deepga's too).
        ale.reset_game()
        self.start = ale.cloneState(include_rng=True)
        reset = env["reset"]
        self.noop = ale_py.Action(int(reset["noop_action"]))
        self.fire_steps = list(reset["fire_steps"]) if reset["fire"] else []
        self.frameskip = int(env["frameskip"])
        if self.frameskip < 2:
            fail(f"frameskip {self.frameskip}: the observation max-pools the last two frames of a step")
        self.frame_cap = frame_cap
        h, w = ale.getScreenDims()
        if [h, w] != list(env["preprocessing"]["screen_size"]):
            fail(f"ale_py's screen is {h} x {w}, the export's {env['preprocessing']['screen_size']}")
        side_h, side_w = env["preprocessing"]["size"]
        self.raw = [np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)]
        self.cur = 0  # raw[cur] is the newest screen
        self.pooled = np.zeros((h, w), np.uint8)
        self.stack = np.zeros((int(env["preprocessing"]["stack"]), side_h, side_w), np.float32)
        self.frames = 0  # frames of agent steps since the reset (the cap counts these)

        # Bilinear taps with half-pixel centres, edge clamped (the JSON's formula).
        def taps(src, dst):
            s = np.maximum((np.arange(dst, dtype=np.float64) + 0.5) * (src / dst) - 0.5, 0.0)
            i0 = np.minimum(np.floor(s).astype(np.int64), src - 1)
            i1 = np.minimum(i0 + 1, src - 1)
            wt = (s - i0).astype(np.float32)
            return i0, i1, np.float32(1.0) - wt, wt

        self.y0, self.y1, wy0, wy1 = taps(h, side_h)
        self.wy0, self.wy1 = wy0[:, None], wy1[:, None]
        self.x0, self.x1, self.wx0, self.wx1 = taps(w, side_w)
        self.inv255 = np.float32(1.0) / np.float32(255.0)

    def over(self):
        return self.ale.game_over(with_truncation=False)

    def grab(self):
        self.cur ^= 1
        self.ale.getScreenGrayscale(self.raw[self.cur])

    def skip(self, action):
        """One agent step of `frameskip` frames (the last two captured), stopping at game
        over: (reward, frames, over)."""
        reward = 0
        for k in range(self.frameskip):
            reward += self.ale.act(action)
            if k + 2 >= self.frameskip:
                self.grab()
            if self.over():
                if k + 2 < self.frameskip:
                    self.grab()
                return reward, k + 1, True
        return reward, self.frameskip, False

    def observe(self):
        np.maximum(self.raw[0], self.raw[1], out=self.pooled)
        r0, r1 = self.pooled[self.y0], self.pooled[self.y1]
        top = r0[:, self.x0] * self.wx0 + r0[:, self.x1] * self.wx1
        bot = r1[:, self.x0] * self.wx0 + r1[:, self.x1] * self.wx1
        self.stack[:-1] = self.stack[1:]
        np.multiply(top * self.wy0 + bot * self.wy1, self.inv255, out=self.stack[-1])

    def restart(self):
        self.ale.restoreState(self.start)
        self.raw[0].fill(0)
        self.raw[1].fill(0)

    def reset(self, noops):
        """The JSON's reset with `noops` no-ops."""
        self.stack.fill(0.0)
        self.frames = 0
        self.restart()
        since = 0
        for _ in range(noops):
            self.ale.act(self.noop)
            self.grab()
            since += 1
            if self.over():
                self.restart()
                since = 0
        for index in self.fire_steps:
            _, n, over = self.skip(self.actions[index])
            since += n
            if over:
                self.restart()
                since = 0
        if since == 0:
            self.grab()
        self.observe()

    def step(self, index):
        """One agent step with action index `index`: (reward, done)."""
        reward, n, over = self.skip(self.actions[index])
        self.frames += n
        self.observe()
        return reward, over or (self.frame_cap > 0 and self.frames >= self.frame_cap)


def load(stem):
    for ext in (".json", ".safetensors"):
        if stem.endswith(ext):
            stem = stem[: -len(ext)]
    js, st = stem + ".json", stem + ".safetensors"
    for p in (js, st):
        if not os.path.isfile(p):
            fail(f"{p} not found: give the STEM that deepga export --out was given")
    try:
        with open(js) as f:
            desc = json.load(f)
    except (OSError, ValueError) as e:
        fail(f"{js}: {e}")
    fmt = desc.get("format")
    if fmt != FORMAT:
        fail(f"{js} is {fmt!r}, not {FORMAT!r}: export the elite again with this deepga (deepga export ELITE --out STEM)")
    return js, desc, load_file(st)


def check_reference(net, ref):
    """deepga's logits for the reference input against PyTorch's: (input, max diff, ok)."""
    shape = tuple(ref["shape"])
    raw = base64.b64decode(ref["input"])
    x = np.frombuffer(raw, dtype="<f4")
    if x.size != math.prod(shape):
        fail(f"reference.input has {x.size} values, its shape {list(shape)} needs {math.prod(shape)}")
    x = torch.from_numpy(x.astype(np.float32).reshape(shape))
    want = torch.tensor(ref["logits"], dtype=torch.float32)
    got = net(x, dropout=float(ref.get("recurrent_dropout", 0.0)))[0]
    diff = float((got - want).abs().max())
    tol = TOLERANCE * float(want.abs().max())
    ok = diff <= tol and greedy(got[None]) == int(ref["action"])
    print(f"reference: max |torch - deepga| = {diff:.3g} over {want.numel()} logits "
          f"(tolerance {TOLERANCE:g} x max |deepga| = {tol:.3g}), "
          f"action {greedy(got[None])} (deepga {ref['action']}): {'ok' if ok else 'FAILED'}")
    return x, diff, ok


def main():
    p = Parser(description="checks a deepga export in PyTorch and plays it with ale-py")
    p.add_argument("stem", help="STEM of deepga export --out STEM (STEM.json, STEM.safetensors)")
    p.add_argument("--episodes", type=int, default=30, help="episodes to play (0: checks only)")
    p.add_argument("--noops", help="comma-separated no-op counts of the episodes (default: deepga eval's)")
    p.add_argument("--frame-cap", type=int, help="frames of agent steps per episode (default: the JSON's eval_frame_cap)")
    p.add_argument("--seed", type=int, default=0, help="seeds the no-ops past the list and evolvable's dropout")
    p.add_argument("--scores", help="write the scores as JSON to this new file")
    a = p.parse_args()
    if a.episodes < 0:
        fail(f"--episodes {a.episodes} must be 0 or more")
    if a.scores and os.path.exists(a.scores):
        fail(f"{a.scores} already exists: nothing was overwritten (remove it or choose another --scores)")
    torch.set_num_threads(1)
    js, desc, weights = load(a.stem)
    net = Net(desc, weights, a.seed)
    ref = desc["reference"]
    x_ref, ref_diff, ok = check_reference(net, ref)
    if not ok:
        fail("the PyTorch network does not give deepga's reference logits", code=1)
    env_desc = desc["env"]
    result = {"export": js, "reference_max_abs_diff": ref_diff, "reference_ok": True}
    if env_desc.get("kind") != "atari":
        if a.episodes > 0:
            fail(f"env.kind is {env_desc.get('kind')!r}: play.py plays Atari exports (the reference check passed; --episodes 0 checks only)")
        return
    frame_cap = env_desc["reset"]["eval_frame_cap"] if a.frame_cap is None else a.frame_cap
    env = Atari(env_desc, frame_cap)
    if len(env.actions) != net.W["out.bias"].shape[0]:
        fail(f"the network has {net.W['out.bias'].shape[0]} outputs, the game {len(env.actions)} actions")

    # Preprocessing check: deepga's reference episode, replayed here.
    env.reset(int(ref["noops"]))
    for index in ref["actions"]:
        env.step(int(index))
    obs_diff = float(np.abs(env.stack - x_ref[0].numpy()).max())
    print(f"observation: play.py's after the reference reset ({ref['noops']} no-ops) and "
          f"actions {ref['actions']}: max |play.py - deepga| = {obs_diff:.3g} "
          f"({'bit-equal' if obs_diff == 0 else 'tolerance %g' % OBS_TOLERANCE})")
    if obs_diff > OBS_TOLERANCE:
        fail("play.py's observation differs from deepga's reference input", code=1)
    result["observation_max_abs_diff"] = obs_diff

    listed = list(desc["evaluation"]["noops"])
    if a.noops is not None:
        try:
            listed = [int(n) for n in a.noops.split(",") if n.strip()]
        except ValueError:
            fail(f"--noops {a.noops!r} is not a comma-separated list of integers")
        if any(n < 0 for n in listed):
            fail(f"--noops {a.noops!r} has a negative count")
    noop_max = int(env_desc["reset"]["noop_max"])
    rng = np.random.default_rng(a.seed)
    noops = [listed[e] if e < len(listed) else (int(rng.integers(1, noop_max + 1)) if noop_max else 0)
             for e in range(a.episodes)]
    if a.episodes > len(listed):
        print(f"play.py: episodes {len(listed)}.. draw their no-ops from --seed {a.seed} "
              f"(deepga eval's are listed for {len(listed)})", file=sys.stderr)
    if net.variant == "evolvable" and net.dropout > 0:
        print(f"play.py: evolvable's recurrent dropout {net.dropout} draws from PyTorch's "
              "generator here, not deepga's stream: the episodes are not deepga's", file=sys.stderr)

    scores, frames, steps = [], [], []
    for e, n in enumerate(noops):
        env.reset(n)
        x = torch.from_numpy(env.stack).unsqueeze(0)  # a view of the stack
        ret, done, k = 0.0, False, 0
        while not done:
            r, done = env.step(greedy(net(x)))
            ret += r
            k += 1
        scores.append(ret)
        frames.append(env.frames)
        steps.append(k)
        print(f"episode {e}: noops {n}, score {ret:g} in {k} steps ({env.frames} frames)", flush=True)
    if scores:
        mean = sum(scores) / len(scores)
        print(f"mean {mean:.1f} over {len(scores)} episodes ({env_desc['game']}, frame cap {frame_cap})")
        result.update({"game": env_desc["game"], "frame_cap": frame_cap, "noops": noops,
                       "scores": scores, "frames": frames, "steps": steps, "mean": mean,
                       "torch": torch.__version__, "ale_py": env.ale_py.__version__})
    if a.scores:
        with open(a.scores, "x") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    try:
        main()
    except SystemExit:
        raise
    except KeyboardInterrupt:
        fail("interrupted")
    except Exception as e:  # one line, whatever went wrong
        fail(f"{type(e).__name__}: {e}")
