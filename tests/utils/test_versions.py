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


def test_cached_for_keeps_one_value_per_module_and_name_until_a_tensor_changes() -> None:
    from torch import nn

    from evo_toolkit.utils.versions import cached_for

    conv = nn.Conv2d(2, 2, 1)
    calls = []

    def make() -> torch.Tensor:
        calls.append(1)
        return conv.weight.detach() * 2

    first = cached_for(conv, "double", [conv.weight, conv.bias], "k", make)
    assert cached_for(conv, "double", [conv.weight, conv.bias], "k", make) is first and len(calls) == 1
    assert set(vars(conv)) == set(vars(nn.Conv2d(2, 2, 1)))  # kept beside the module, not in it
    with torch.no_grad():
        conv.bias.add_(1.0)  # any listed tensor changing in place
    cached_for(conv, "double", [conv.weight, conv.bias], "k", make)
    cached_for(conv, "double", [conv.weight, conv.bias], "other key", make)
    assert len(calls) == 3
    with torch.inference_mode():
        frozen = nn.Conv2d(2, 2, 1)
    for _ in range(2):
        cached_for(frozen, "double", [frozen.weight], "k", make)
    assert len(calls) == 5  # inference tensors: nothing kept
