"""Time the reference's training update and acting forward in PyTorch, one thread.

Written for this project from the behaviour description in REFERENCE-BEHAVIOUR §2-§4 (not
copied from the reference repository). It builds the networks of the paper's Gridverse
configuration (batch 32, context 50, d_model 128, 8 heads, 2 layers, 6-integer observations with
a shared 8-wide embedding over 23 values, 6 actions) and times what one gradient step does:
the policy forward on the windows, the two no-grad forwards on the next windows (policy argmax
and target value, double DQN), the MSE over every position, backward, global-norm clipping at
1.0 and an Adam step. `dtqn bench-update` times the same update in burn on the same shapes.

Prints one `key: value` line per figure on stdout:
  python bench_update.py --model dtqn --reps 30
"""

import argparse
import statistics
import sys
import time

import torch
from torch import nn
from torch.nn import functional as F

B, K, OBS_DIM, VOCAB, PAD, N_ACTIONS, EMBED = 32, 50, 6, 23, 22, 6, 8


def init_weights(module):
    """N(0, 0.02) weights and zero biases for linear and embedding layers, as the reference."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        module.weight.data.normal_(0.0, 0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            module.bias.data.zero_()
    elif isinstance(module, nn.MultiheadAttention):
        module.in_proj_weight.data.normal_(0.0, 0.02)
        module.in_proj_bias.data.zero_()
    elif isinstance(module, nn.LayerNorm):
        module.weight.data.fill_(1.0)
        module.bias.data.zero_()


class ObsEmbedding(nn.Module):
    """One embedding table shared by every feature, flattened, then a linear map to d_model."""

    def __init__(self, d_model):
        super().__init__()
        self.table = nn.Embedding(VOCAB, EMBED)
        self.proj = nn.Linear(EMBED * OBS_DIM, d_model)

    def forward(self, obs):
        return self.proj(self.table(obs).flatten(start_dim=-2))


class PostNormBlock(nn.Module):
    """Causal self-attention and a 4d feed-forward, ReLU on each sublayer, residual, post-LN."""

    def __init__(self, d_model, heads, fast_attention):
        super().__init__()
        self.attention = nn.MultiheadAttention(d_model, heads, dropout=0.0, batch_first=True)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.ffn = nn.Sequential(
            nn.Linear(d_model, 4 * d_model), nn.ReLU(), nn.Linear(4 * d_model, d_model)
        )
        # The reference keeps the head-averaged weights for plots, which needs them computed.
        self.need_weights = not fast_attention
        self.weights = None

    def forward(self, x, mask):
        a, self.weights = self.attention(x, x, x, attn_mask=mask, need_weights=self.need_weights)
        x = self.norm1(x + F.relu(a))
        return self.norm2(x + F.relu(self.ffn(x)))


class Dtqn(nn.Module):
    def __init__(self, d_model=128, heads=8, layers=2, fast_attention=False):
        super().__init__()
        self.embed = ObsEmbedding(d_model)
        self.positions = nn.Parameter(torch.zeros(1, K, d_model))
        self.blocks = nn.ModuleList(
            PostNormBlock(d_model, heads, fast_attention) for _ in range(layers)
        )
        upper = torch.triu(torch.full((K, K), float("-inf")), diagonal=1)
        self.register_buffer("mask", upper)
        self.norm = nn.LayerNorm(d_model)
        self.head = nn.Sequential(
            nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, N_ACTIONS)
        )
        self.apply(init_weights)

    def forward(self, obs):
        length = obs.shape[1]
        x = self.embed(obs) + self.positions[:, :length]
        mask = self.mask[:length, :length]
        for block in self.blocks:
            x = block(x, mask)
        return self.head(self.norm(x))


class Drqn(nn.Module):
    """Embedding, one LSTM run over the packed real prefix, padded outputs set to the pad value."""

    def __init__(self, d_model=128):
        super().__init__()
        self.embed = ObsEmbedding(d_model)
        self.lstm = nn.LSTM(d_model, d_model, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, N_ACTIONS)
        )
        self.apply(init_weights)
        for name, p in self.lstm.named_parameters():
            if "weight" in name:
                p.data.normal_(0.0, 0.02)
            else:
                p.data.zero_()

    def forward(self, obs, lengths):
        x = self.embed(obs)
        packed = nn.utils.rnn.pack_padded_sequence(
            x, lengths, batch_first=True, enforce_sorted=False
        )
        out, _ = self.lstm(packed)
        out, _ = nn.utils.rnn.pad_packed_sequence(
            out, batch_first=True, padding_value=float(PAD), total_length=obs.shape[1]
        )
        return self.head(out)


def synthetic_batch(generator):
    obs = torch.randint(2, 15, (B, K, OBS_DIM), generator=generator)
    next_obs = torch.randint(2, 15, (B, K, OBS_DIM), generator=generator)
    actions = torch.randint(0, N_ACTIONS, (B, K, 1), generator=generator)
    rewards = torch.full((B, K), -0.05)
    done = (torch.arange(B * K) % 17 == 0).float().reshape(B, K)
    lengths = torch.full((B,), K, dtype=torch.long)
    return obs, next_obs, actions, rewards, done, lengths


def make_update(policy, target, optimiser, batch, recurrent, gamma=0.99):
    obs, next_obs, actions, rewards, done, lengths = batch
    run = (lambda net, o: net(o, lengths)) if recurrent else (lambda net, o: net(o))

    def update():
        q = run(policy, obs).gather(2, actions).squeeze(-1)
        with torch.no_grad():
            best = run(policy, next_obs).argmax(dim=2, keepdim=True)
            next_q = run(target, next_obs).gather(2, best).squeeze(-1)
            y = rewards + gamma * (1.0 - done) * next_q
        loss = F.mse_loss(q, y)
        optimiser.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(policy.parameters(), 1.0, error_if_nonfinite=True)
        optimiser.step()
        return loss.item()

    return update


def median_ms(fn, reps, warmup):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=["dtqn", "drqn"], default="dtqn")
    parser.add_argument("--reps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--fast-attention",
        action="store_true",
        help="skip the attention weights (need_weights=False), which the reference computes",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(1)
    generator = torch.Generator().manual_seed(0)
    batch = synthetic_batch(generator)
    recurrent = args.model == "drqn"
    if recurrent:
        policy, target = Drqn(), Drqn()
    else:
        policy = Dtqn(fast_attention=args.fast_attention)
        target = Dtqn(fast_attention=args.fast_attention)
    target.load_state_dict(policy.state_dict())
    target.eval()
    optimiser = torch.optim.Adam(policy.parameters(), lr=3e-4, eps=1e-8)
    update = make_update(policy, target, optimiser, batch, recurrent)
    print(f"torch_version: {torch.__version__}")
    print(f"threads: {torch.get_num_threads()}")
    print(f"update_ms_median: {median_ms(update, args.reps, args.warmup):.3f}")
    if not recurrent:
        history = (torch.arange(K * OBS_DIM) % 12 + 2).reshape(1, K, OBS_DIM)
        policy.eval()

        def act():
            with torch.no_grad():
                return policy(history)[0, -1].argmax().item()

        print(f"act_ms_median: {median_ms(act, max(args.reps, 200), 20):.4f}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
