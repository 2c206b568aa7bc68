"""A linear-chain conditional random field over token tags, as DIET's entity layer.

The transformer gives each token a score per tag (the emissions, ``(B, T, K)``); the CRF adds a
learned score for each pair of consecutive tags (``transitions[i, j]``: tag i then tag j), so
that a path's score is the sum of its emissions and transitions. Training maximises the
log-likelihood of the true path: its score minus the log-sum over all paths (the forward
algorithm). Decoding takes the best path (Viterbi); each token's confidence is the marginal
probability of its tag (forward-backward), which is what a caller can threshold. Sequences of a
batch have their own lengths (``mask``), padded at the end.
"""

from __future__ import annotations

import torch
from torch import nn


class CRF(nn.Module):
    """Transition scores between ``num_tags`` tags and the CRF's likelihood and decoding."""

    def __init__(self, num_tags: int) -> None:
        super().__init__()
        self.num_tags = num_tags
        self.transitions = nn.Parameter(torch.zeros(num_tags, num_tags))

    def log_likelihood(self, emissions: torch.Tensor, tags: torch.Tensor,
                       mask: torch.Tensor) -> torch.Tensor:
        """Log p(tags | emissions) per sequence, (B,). emissions (B, T, K), tags (B, T) long,
        mask (B, T) bool with every sequence's tokens first; each sequence has one token or
        more."""
        return self._path_score(emissions, tags, mask) - self._log_partition(emissions, mask)

    def _path_score(self, emissions: torch.Tensor, tags: torch.Tensor,
                    mask: torch.Tensor) -> torch.Tensor:
        mask_f = mask.to(emissions.dtype)
        emitted = emissions.gather(2, tags.unsqueeze(-1)).squeeze(-1)  # (B, T)
        score = (emitted * mask_f).sum(dim=1)
        transition = self.transitions[tags[:, :-1], tags[:, 1:]]  # (B, T-1)
        return score + (transition * mask_f[:, 1:]).sum(dim=1)

    def _log_partition(self, emissions: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        alpha = emissions[:, 0]  # (B, K)
        for t in range(1, emissions.shape[1]):
            step = torch.logsumexp(alpha.unsqueeze(2) + self.transitions.unsqueeze(0),
                                   dim=1) + emissions[:, t]  # (B, K)
            alpha = torch.where(mask[:, t].unsqueeze(1), step, alpha)
        return torch.logsumexp(alpha, dim=1)

    @torch.no_grad()
    def decode(self, emissions: torch.Tensor, mask: torch.Tensor
               ) -> tuple[list[list[int]], list[list[float]]]:
        """The best tag path of each sequence (Viterbi) and each token's marginal probability
        of its tag on that path (forward-backward)."""
        batch, length, _ = emissions.shape
        lengths = mask.sum(dim=1).tolist()
        score = emissions[:, 0]
        back = []
        for t in range(1, length):
            total = score.unsqueeze(2) + self.transitions.unsqueeze(0)  # (B, K, K)
            best, index = total.max(dim=1)
            back.append(index)
            score = torch.where(mask[:, t].unsqueeze(1), best + emissions[:, t], score)
        marginals = self._marginals(emissions, mask)
        paths, confidences = [], []
        for b in range(batch):
            n = int(lengths[b])
            tag = int(score[b].argmax())
            path = [tag]
            for t in range(n - 1, 0, -1):
                tag = int(back[t - 1][b, tag])
                path.append(tag)
            path.reverse()
            paths.append(path)
            confidences.append([float(marginals[b, t, path[t]]) for t in range(n)])
        return paths, confidences

    def _marginals(self, emissions: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """p(tag at t | emissions), (B, T, K), by forward-backward in log space."""
        batch, length, num_tags = emissions.shape
        alphas = [emissions[:, 0]]
        for t in range(1, length):
            step = torch.logsumexp(alphas[-1].unsqueeze(2) + self.transitions.unsqueeze(0),
                                   dim=1) + emissions[:, t]
            alphas.append(torch.where(mask[:, t].unsqueeze(1), step, alphas[-1]))
        betas = [torch.zeros(batch, num_tags, dtype=emissions.dtype)] * length
        for t in range(length - 2, -1, -1):
            step = torch.logsumexp(self.transitions.unsqueeze(0)
                                   + (emissions[:, t + 1] + betas[t + 1]).unsqueeze(1), dim=2)
            betas[t] = torch.where(mask[:, t + 1].unsqueeze(1), step, betas[t + 1])
        log_z = torch.logsumexp(alphas[-1], dim=1)  # (B,)
        alpha, beta = torch.stack(alphas, dim=1), torch.stack(betas, dim=1)  # (B, T, K)
        return torch.exp(alpha + beta - log_z.view(batch, 1, 1))
