"""tensor_versions: version counters of ordinary tensors, None for inference tensors."""

import torch

from evo_toolkit.utils.versions import tensor_versions


def test_versions_follow_in_place_changes_and_skip_none() -> None:
    a, b = torch.zeros(3), torch.ones(2)
    before = tensor_versions([a, None, b])
    assert before is not None and before[1] is None
    a.add_(1.0)
    after = tensor_versions([a, None, b])
    assert after is not None and after != before and after[2] == before[2]


def test_inference_tensors_have_no_versions() -> None:
    with torch.inference_mode():
        c = torch.zeros(2)
    assert tensor_versions([torch.zeros(1), c]) is None
    assert tensor_versions([]) == ()
