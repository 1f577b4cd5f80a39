"""Random-shift image augmentation (Kostrikov et al., DrQ, 2020): every image of a batch is
padded by replicating its border and cropped back at its own random offset, so the student
cannot memorise exact pixel positions of a few demonstrations."""

from __future__ import annotations

import torch
from torch.nn import functional


def random_shift(images: torch.Tensor, shift: int, generator: torch.Generator) -> torch.Tensor:
    """Images ``... x 3 x S x S`` (any dtype), each shifted by up to ``shift`` pixels in x and y
    independently; same shape and dtype."""
    if shift <= 0:
        return images
    size = images.shape[-1]
    flat = images.reshape(-1, *images.shape[-3:])
    count = flat.shape[0]
    padded = functional.pad(flat.float(), (shift, shift, shift, shift), mode="replicate")
    offsets = torch.randint(0, 2 * shift + 1, (count, 2), generator=generator)
    span = torch.arange(size)
    rows = (offsets[:, 1, None] + span)[:, :, None]
    cols = (offsets[:, 0, None] + span)[:, None, :]
    # B x S x S x 3 from advanced indexing over (image, row, col), the channel axis kept.
    cropped = padded.permute(0, 2, 3, 1)[torch.arange(count)[:, None, None], rows, cols]
    return cropped.permute(0, 3, 1, 2).to(images.dtype).reshape(images.shape)
