"""Language queries with CLIP (local weights only), LERF-style relevancy.

Each object gets a CLIP image embedding: the mean over its best scan views of the
embedding of a square crop around it (the views where most of its Gaussians project),
computed once and kept on the model. A query's relevancy for an object is the LERF
score: for every canonical negative ("object", "things", "stuff", "texture") the
softmax probability of the query against that negative at temperature 10, the minimum
over negatives. 0.5 means "no better than a generic word".

What differs from the paper, said plainly: POGS distils CLIP into a hash-grid field
over the scene and queries it per Gaussian; here the embedding is per object from its
scan views. Objects are what the tree acts on, and this needs no extra training pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

NEGATIVES = ("object", "things", "stuff", "texture")


@dataclass
class ClipModel:
    model: Any
    tokenizer: Any
    size: int
    device: str = "cpu"

    @classmethod
    def load(cls, weights: str, device: str = "cpu") -> ClipModel:
        try:
            from transformers import CLIPModel, CLIPTokenizer
        except ImportError as exc:
            raise ImportError("clip queries need transformers: pip install -e '.[models]'") from exc
        try:
            model = CLIPModel.from_pretrained(weights, local_files_only=True).eval().to(device)
            tok = CLIPTokenizer.from_pretrained(weights, local_files_only=True)
        except OSError as exc:
            raise FileNotFoundError(
                f"CLIP weights not found at '{weights}' (nothing is downloaded): save "
                "CLIPModel and CLIPTokenizer with save_pretrained(DIR) on a machine with "
                "internet, then set the query's weights: DIR"
            ) from exc
        return cls(model, tok, model.config.vision_config.image_size, device)

    def text(self, texts: list[str]) -> np.ndarray:
        import torch

        batch = self.tokenizer(texts, padding=True, return_tensors="pt").to(self.device)
        with torch.no_grad():
            e = self.model.get_text_features(**batch)
        e = getattr(e, "pooler_output", e)
        return _unit(e.cpu().numpy())

    def image(self, crops: list[np.ndarray]) -> np.ndarray:
        import torch

        mean = np.array([0.4815, 0.4578, 0.4082], np.float32)
        std = np.array([0.2686, 0.2613, 0.2758], np.float32)
        x = np.stack(
            [(cv2.resize(c.astype(np.float32), (self.size, self.size)) - mean) / std for c in crops]
        ).transpose(0, 3, 1, 2)
        with torch.no_grad():
            e = self.model.get_image_features(pixel_values=torch.tensor(x, device=self.device))
        e = getattr(e, "pooler_output", e)
        return _unit(e.cpu().numpy())


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True).clip(min=1e-9)


def relevancy(query: np.ndarray, negatives: np.ndarray, images: np.ndarray) -> np.ndarray:
    """LERF relevancy of each image embedding (M, D) for a query (D,) against negatives."""
    sq = images @ query  # (M,)
    sn = images @ negatives.T  # (M, K)
    p = np.exp(10 * sq)[:, None] / (np.exp(10 * sq)[:, None] + np.exp(10 * sn))
    return p.min(axis=1)


def object_crops(model: Any, views: int = 3, pad: float = 0.25) -> dict[str, list[np.ndarray]]:
    """Square crops of every object from the scan views that show most of it."""
    from pogs_bt.perception.splat.dataset import load_dataset

    dataset = model.meta.get("dataset")
    if not dataset:
        raise FileNotFoundError("the model names no scan dataset to crop objects from")
    ds = load_dataset(dataset)
    means = model.splat.params["means"].detach().cpu().numpy()
    out: dict[str, list[np.ndarray]] = {}
    for o in model.objects:
        pts = means[o.indices]
        scored = []
        for i, f in enumerate(ds.frames):
            T, K = f.T_world_camera, f.K
            c = (pts - T[:3, 3]) @ T[:3, :3]
            ok = c[:, 2] > 0.05
            u = K[0, 0] * c[ok, 0] / c[ok, 2] + K[0, 2]
            v = K[1, 1] * c[ok, 1] / c[ok, 2] + K[1, 2]
            inside = (u >= 0) & (u < f.width) & (v >= 0) & (v < f.height)
            if inside.sum() > 10:
                scored.append((int(inside.sum()), i, u[inside], v[inside]))
        crops = []
        for _, i, u, v in sorted(scored, key=lambda s: -s[0])[:views]:
            img = ds.frames[i].image()
            side = max(u.max() - u.min(), v.max() - v.min()) * (1 + pad)
            cu, cv_ = (u.max() + u.min()) / 2, (v.max() + v.min()) / 2
            x0, y0 = int(max(cu - side / 2, 0)), int(max(cv_ - side / 2, 0))
            x1, y1 = int(min(cu + side / 2, img.shape[1])), int(min(cv_ + side / 2, img.shape[0]))
            if x1 - x0 > 4 and y1 - y0 > 4:
                crops.append(img[y0:y1, x0:x1])
        if crops:
            out[o.name] = crops
    return out


def query_objects(
    model: Any, text: str, threshold: float = 0.55, weights: str = "openai/clip-vit-base-patch16"
) -> tuple[str, float]:
    """The object most relevant to ``text`` and its relevancy; NoMatch below threshold."""
    from pogs_bt.perception.language import NoMatch

    cache = model.__dict__.setdefault("_clip", {})
    if "model" not in cache:
        cache["model"] = ClipModel.load(weights)
    clip: ClipModel = cache["model"]
    if "objects" not in cache:
        crops = object_crops(model)
        cache["objects"] = {n: _unit(clip.image(c).mean(0)) for n, c in crops.items()}
    names = list(cache["objects"])
    if not names:
        raise NoMatch("no object has a scan view to compare with")
    images = np.stack([cache["objects"][n] for n in names])
    q = clip.text([text])[0]
    neg = clip.text(list(NEGATIVES))
    rel = relevancy(q, neg, images)
    best = int(np.argmax(rel))
    if rel[best] < threshold:
        raise NoMatch(
            f"no object is relevant to '{text}' (best {names[best]} at {rel[best]:.2f}); "
            f"known objects: {', '.join(names)}"
        )
    return names[best], float(rel[best])
