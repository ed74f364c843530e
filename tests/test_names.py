"""The one list of model and controller names, and the labels every table and figure reads."""

from quadtank import controllers
from quadtank.core import names


def test_every_name_has_a_label_a_row_label_and_a_style():
    assert set(names.CONTROLLER_NAMES) == set(names.NAMES) and len(set(names.CONTROLLER_NAMES)) == 6
    assert names.MODEL_NAMES == tuple(n for n in names.CONTROLLER_NAMES if n != "dpid")
    for n in names.CONTROLLER_NAMES:
        label, color, linestyle = names.style(n)
        assert label == names.label(n) and color.startswith("C") and linestyle
        assert names.short_label(n)
    assert len({names.style(n)[1] for n in names.CONTROLLER_NAMES}) == 6  # no two share a colour


def test_an_unregistered_name_is_its_own_label():
    assert names.label("mine") == names.short_label("mine") == "mine"
    assert names.style("mine") == ("mine", None, "-")


def test_the_controller_registry_is_built_on_the_names():
    assert tuple(controllers.REGISTRY) == names.CONTROLLER_NAMES
    for n, entry in controllers.REGISTRY.items():
        assert (entry.label, entry.short, entry.needs_model) == (names.label(n), names.short_label(n),
                                                                  names.NAMES[n].needs_model)
    assert controllers.MODEL_NAMES is names.MODEL_NAMES
