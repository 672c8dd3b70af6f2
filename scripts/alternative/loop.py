#!/usr/bin/env python3
"""The alternative of `deepga bench`: the plain training loop a researcher would write.

One policy network (torch.nn, the same Large or Small net as deepga, or the Large net with
the author's released recurrent layer, TF-style SAME padding) plays the game through ale_py.ALEInterface on ONE thread, one agent step at a
time: batch-1 forward under torch.no_grad(), action = argmax, 4 emulator frames, the
same preprocessing as deepga (docs/atari.md), reset on game over. No mutation, no
bookkeeping. After a warm-up of WARMUP_STEPS agent steps it plays --frames frames
(counted as deepga counts them: the frames of agent steps, not those of resets) and
prints one line of JSON on stdout:

  {"net", "game", "frames", "seconds", "frames_per_second", "env_step_ms",
   "forward_ms", "torch", "ale_py", ...}

env_step_ms is the mean agent step (4 frames + max-pool, resize, stack) and forward_ms
the mean batch-1 forward with its argmax, both timed inside the same loop; seconds
also holds the resets. Errors: one line on stderr, exit code 2.

Installed by scripts/alternative/setup.sh; run with the python it prints:
  <venv>/bin/python scripts/alternative/loop.py --net large --game frostbite --frames 20000
"""
import os

# One thread everywhere, before numpy and torch load their thread pools.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

FRAMESKIP = 4  # emulator frames per agent step (env.frameskip)
NOOP_MAX = 30  # no-ops at reset, uniform in 1..=NOOP_MAX (env.noop_max)
FRAME_CAP = 20_000  # frames of agent steps per episode (env.train_frame_cap)
STACK = 4  # frames in the observation
SIDE = 84  # observation side
WARMUP_STEPS = 200  # agent steps played before the clock starts
FIRE = 1  # ALE action code of FIRE
SETUP_HINT = "run bash scripts/alternative/setup.sh and use the python it prints"


def fail(message):
    """One line on stderr, exit code 2."""
    print("loop.py: error: " + " ".join(str(message).split()), file=sys.stderr)
    sys.exit(2)


class Parser(argparse.ArgumentParser):
    def error(self, message):
        fail(f"{message} (usage: loop.py --net large|small|released --game frostbite --frames N --seed S)")


try:
    import numpy as np
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
    import ale_py
    from ale_py import roms
except ImportError as e:
    fail(f"cannot import {e.name or e}: {SETUP_HINT}")


def same_pad(size, k, stride):
    """TF SAME: output size and (before, after) padding, the extra one after."""
    out = math.ceil(size / stride)
    total = max((out - 1) * stride + k - size, 0)
    return out, total // 2, total - total // 2


class SameConv(nn.Module):
    """Convolution with TF SAME padding on a square input, then ReLU. Like deepga, an
    even padding goes into the convolution and an uneven one through F.pad first."""

    def __init__(self, cin, cout, k, stride, size):
        super().__init__()
        self.out, before, after = same_pad(size, k, stride)
        self.pad = None if before == after else (before, after, before, after)
        self.conv = nn.Conv2d(cin, cout, k, stride, padding=before if before == after else 0)

    def forward(self, x):
        if self.pad is not None:
            x = F.pad(x, self.pad)
        return F.relu(self.conv(x))


class Released(nn.Module):
    """The thesis author's released recurrent layer (RecurrentLargeModel of the
    river_patch.patch in WatchJolley/deep-neuro-toolbox, deepga's net.recurrent =
    "released"): a full 3 x 3 convolution C -> C, zero padding 1, no bias, applied as
    r = o + conv(o), then 19 times r = r + conv(r), then ReLU."""

    ITERATIONS = 20

    def __init__(self, channels):
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, 3, 1, padding=1, bias=False)

    def forward(self, o):
        r = o + self.conv(o)
        for _ in range(self.ITERATIONS - 1):
            r = r + self.conv(r)
        return F.relu(r)


class Net(nn.Module):
    """Large (Nature DQN): conv 32 8x8/4, 64 4x4/2, 64 3x3/1, fc 512, fc actions.
    Small (A3C): conv 16 8x8/4, 32 4x4/2, fc 256, fc actions. "released": Large with the
    author's released recurrent layer after conv1's ReLU (Released). ReLU after every
    hidden layer; flattened in (channel, row, column) order, as deepga."""

    PLANS = {
        "large": ([(32, 8, 4), (64, 4, 2), (64, 3, 1)], 512),
        "small": ([(16, 8, 4), (32, 4, 2)], 256),
        "released": ([(32, 8, 4), (64, 4, 2), (64, 3, 1)], 512),
    }

    def __init__(self, net, actions):
        super().__init__()
        convs, hidden = self.PLANS[net]
        layers, cin, size = [], STACK, SIDE
        for cout, k, stride in convs:
            layers.append(SameConv(cin, cout, k, stride, size))
            cin, size = cout, layers[-1].out
            if net == "released" and len(layers) == 1:
                layers.append(Released(cout))
        self.convs = nn.Sequential(*layers)
        self.flat = cin * size * size  # 64 * 11 * 11 = 7744 (Large), 32 * 11 * 11 = 3872 (Small)
        self.fc = nn.Linear(self.flat, hidden)
        self.out = nn.Linear(hidden, actions)
        # deepga's initialisation (src/nn/layout.rs): N(0, 1/fan_in) weights, zero biases,
        # the output layer and the released layer's weights scaled by 0.1.
        recurrent = [m.conv for m in self.modules() if isinstance(m, Released)]
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Linear)):
                fan_in = m.weight[0].numel()
                scale = 0.1 if m is self.out or m in recurrent else 1.0
                nn.init.normal_(m.weight, 0.0, scale / math.sqrt(fan_in))
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def forward(self, x):
        h = self.convs(x).flatten(1)
        return self.out(F.relu(self.fc(h)))


class Atari:
    """deepga's Atari protocol (docs/atari.md) on ale_py.ALEInterface, sticky actions off."""

    def __init__(self, game, seed):
        ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ale_py warns, then returns None
                rom = roms.get_rom_path(game)
        except Exception:
            rom = None
        if rom is None:
            fail(f"no ROM {game!r} in ale_py {ale_py.__version__}: use a ROM id such as frostbite")
        ale = ale_py.ALEInterface()
        ale.setInt("random_seed", 0)
        ale.setInt("frame_skip", 1)
        ale.setFloat("repeat_action_probability", 0.0)
        ale.setInt("max_num_frames_per_episode", 0)
        ale.setBool("color_averaging", False)
        ale.loadROM(rom)
        self.ale = ale
        self.actions = ale.getMinimalActionSet()
        # Every episode starts from this snapshot, as deepga's (ale_restore_start).
        ale.reset_game()
        self.start = ale.cloneState(include_rng=True)
        self.fire_reset = len(self.actions) >= 3 and self.actions[1].value == FIRE
        self.noop = ale_py.Action.NOOP
        self.rng = np.random.default_rng(seed)
        h, w = ale.getScreenDims()
        self.raw = [np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)]
        self.cur = 0  # raw[cur] is the newest screen
        self.pooled = np.zeros((h, w), np.uint8)
        self.stack = np.zeros((STACK, SIDE, SIDE), np.float32)  # oldest first
        self.frames = 0  # frames of agent steps since the reset (the cap counts these)

        # Bilinear taps with half-pixel centres, edge clamped (deepga's Resizer).
        def taps(src, dst):
            scale = src / dst
            s = np.maximum((np.arange(dst, dtype=np.float64) + 0.5) * scale - 0.5, 0.0)
            i0 = np.minimum(np.floor(s).astype(np.int64), src - 1)
            i1 = np.minimum(i0 + 1, src - 1)
            wt = (s - i0).astype(np.float32)
            return i0, i1, np.float32(1.0) - wt, wt

        self.y0, self.y1, wy0, wy1 = taps(h, SIDE)
        self.wy0, self.wy1 = wy0[:, None], wy1[:, None]
        self.x0, self.x1, self.wx0, self.wx1 = taps(w, SIDE)
        self.inv255 = np.float32(1.0) / np.float32(255.0)

    def grab(self):
        self.cur ^= 1
        self.ale.getScreenGrayscale(self.raw[self.cur])

    def frame(self, action, capture):
        reward = self.ale.act(action)
        if capture:
            self.grab()
        return reward

    def skip(self, action):
        """One agent step of FRAMESKIP frames (the last two captured), stopping at game
        over: (reward, frames, over)."""
        reward = 0
        for k in range(FRAMESKIP):
            reward += self.frame(action, k + 2 >= FRAMESKIP)
            if self.ale.game_over(with_truncation=False):
                if k + 2 < FRAMESKIP:
                    self.grab()
                return reward, k + 1, True
        return reward, FRAMESKIP, False

    def observe(self):
        """Max-pool the two screens, resize to 84 x 84 in f32 / 255, push on the stack."""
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

    def reset(self):
        """Uber's tf_atari.cpp reset, as deepga: snapshot, 1..30 single-frame no-ops,
        FIRE then the third action for FIRE games, restarting if the game ends."""
        self.stack.fill(0.0)
        self.frames = 0
        noops = int(self.rng.integers(1, NOOP_MAX + 1))
        self.restart()
        since = 0
        for _ in range(noops):
            self.frame(self.noop, True)
            since += 1
            if self.ale.game_over(with_truncation=False):
                self.restart()
                since = 0
        if self.fire_reset:
            for index in (1, 2):
                _, n, over = self.skip(self.actions[index])
                since += n
                if over:
                    self.restart()
                    since = 0
        if since == 0:
            self.grab()
        self.observe()

    def step(self, index):
        """One agent step with the index-th minimal action: (reward, frames, done)."""
        reward, n, over = self.skip(self.actions[index])
        self.frames += n
        self.observe()
        return reward, n, over or self.frames >= FRAME_CAP


def main():
    p = Parser(description="deepga bench's alternative: a plain ale-py + PyTorch loop")
    p.add_argument("--net", choices=["large", "small", "released"], default="large")
    p.add_argument("--game", default="frostbite")
    p.add_argument("--frames", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    if a.frames <= 0:
        fail(f"--frames must be positive, not {a.frames}")

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass  # already set, or inter-op work already started
    if torch.get_num_threads() != 1:
        fail(f"torch runs {torch.get_num_threads()} threads, not 1")
    torch.manual_seed(a.seed)

    env = Atari(a.game, a.seed)
    net = Net(a.net, len(env.actions)).eval()
    x = torch.from_numpy(env.stack).unsqueeze(0)  # 1 x 4 x 84 x 84, a view of the stack

    def play(frames):
        """Plays until `frames` frames of agent steps: (frames, steps, episodes,
        env seconds, forward seconds, actions chosen)."""
        done_frames = steps = episodes = 0
        t_env = t_fwd = 0.0
        chosen = np.zeros(len(env.actions), np.int64)
        clock = time.perf_counter
        while done_frames < frames:
            t0 = clock()
            with torch.no_grad():
                action = int(net(x).argmax())
            t1 = clock()
            _, n, done = env.step(action)
            t2 = clock()
            t_fwd += t1 - t0
            t_env += t2 - t1
            chosen[action] += 1
            done_frames += n
            steps += 1
            if done:
                env.reset()
                episodes += 1
        return done_frames, steps, episodes, t_env, t_fwd, chosen

    env.reset()
    play(WARMUP_STEPS * FRAMESKIP)
    env.reset()
    t = time.perf_counter()
    frames, steps, episodes, t_env, t_fwd, chosen = play(a.frames)
    seconds = time.perf_counter() - t

    print(json.dumps({
        "net": a.net,
        "game": a.game,
        "frames": frames,
        "seconds": seconds,
        "frames_per_second": frames / seconds,
        "env_step_ms": 1e3 * t_env / steps,
        "forward_ms": 1e3 * t_fwd / steps,
        "torch": torch.__version__,
        "ale_py": ale_py.__version__,
        "steps": steps,
        "episodes": episodes,
        "distinct_actions": int((chosen > 0).sum()),
        "threads": torch.get_num_threads(),
    }), flush=True)


if __name__ == "__main__":
    try:
        main()
    except SystemExit:
        raise
    except KeyboardInterrupt:
        fail("interrupted")
    except Exception as e:  # one line, whatever went wrong
        fail(f"{type(e).__name__}: {e}")
