import pytest

from maskgd.splits import Split, make_split

SAMPLES = [f"{i:04d}" for i in range(100, 200)]
OBJECTS = [str(i // 5) for i in range(100)]  # 20 objects, 5 images each
OBJECT_OF = dict(zip(SAMPLES, OBJECTS, strict=True))


def all_parts(split: Split) -> list[list[str]]:
    return list(split.parts.values())


@pytest.mark.parametrize("protocol", ["joint", "image_wise", "object_wise"])
def test_parts_are_disjoint_and_cover_every_sample(protocol):
    split = make_split(SAMPLES, OBJECTS, protocol=protocol)
    parts = all_parts(split)
    assert sum(len(p) for p in parts) == len(SAMPLES) == len(set().union(*map(set, parts)))
    assert split.val and split.train


def test_object_wise_tests_share_no_object_with_training():
    for protocol in ("joint", "object_wise"):
        split = make_split(SAMPLES, OBJECTS, protocol=protocol)
        training_objects = {OBJECT_OF[i] for i in split.train + split.val}
        assert not training_objects & {OBJECT_OF[i] for i in split.test["object_wise"]}
        assert len(split.test["object_wise"]) == 20  # 4 of 20 objects, 5 images each
    object_split = make_split(SAMPLES, OBJECTS, protocol="object_wise")
    assert not {OBJECT_OF[i] for i in object_split.train} & {OBJECT_OF[i] for i in object_split.val}


def test_joint_image_wise_test_shows_objects_seen_in_training():
    split = make_split(SAMPLES, OBJECTS)
    training_objects = {OBJECT_OF[i] for i in split.train}
    assert {OBJECT_OF[i] for i in split.test["image_wise"]} <= training_objects


def test_same_seed_same_split_other_seed_other_split(tmp_path):
    first, again = (
        make_split(SAMPLES, OBJECTS, seed=3),
        make_split(list(reversed(SAMPLES)), list(reversed(OBJECTS)), seed=3),
    )
    assert first == again
    assert make_split(SAMPLES, OBJECTS, seed=4).test != first.test
    (tmp_path / "split.json").write_text(first.to_json())
    assert Split.read(tmp_path / "split.json") == first


def test_folds_cover_every_image_once():
    tests = [set(make_split(SAMPLES, OBJECTS, protocol="image_wise", fold=f).test["image_wise"]) for f in range(5)]
    assert sum(len(t) for t in tests) == len(SAMPLES) and set().union(*tests) == set(SAMPLES)
    assert all(len(t) == 20 for t in tests)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"protocol": "scene_wise"}, "protocol"),
        ({"folds": 5, "fold": 5}, "fold"),
        ({"folds": 50}, "objects cannot fill"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_split(SAMPLES, OBJECTS, **kwargs)
    with pytest.raises(ValueError, match="unique"):
        make_split(SAMPLES + SAMPLES[:1], OBJECTS + OBJECTS[:1])
