import numpy as np
import pytest

from g2p.canvas import (
    FORWARD_FALLBACK,
    PAD_GRAY,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    Canvas,
    Region,
    format_coordinate,
    parse_coordinate,
)

C = Canvas()


def test_default_canvas_size():
    assert (C.width, C.height) == (320, 262)


@pytest.mark.parametrize(
    "coord, region",
    [(TURN_LEFT, Region.LEFT), (TURN_RIGHT, Region.RIGHT), (STOP, Region.STOP), (FORWARD_FALLBACK, Region.RGB)],
)
def test_special_coordinates_fall_in_their_regions(coord, region):
    assert C.region(np.array(coord)) == region


@pytest.mark.parametrize(
    "coord, region",
    [((0, 999), Region.LEFT), ((999, 999), Region.RIGHT), ((0, 0), Region.LEFT), ((999, 0), Region.RIGHT),
     ((500, 0), Region.RGB), ((500, 500), Region.RGB)],
)
def test_corner_rule_side_pads_win(coord, region):
    assert C.region(np.array(coord)) == region


def test_region_boundaries_in_pixels():
    rows = np.array([0, 0, 0, 0, 255, 256, 261, 261])
    cols = np.array([31, 32, 287, 288, 100, 100, 31, 288])
    expected = [Region.LEFT, Region.RGB, Region.RGB, Region.RIGHT, Region.RGB, Region.STOP, Region.LEFT, Region.RIGHT]
    assert C.region_of_pixel(rows, cols).tolist() == expected


def test_region_map_counts():
    m = C.region_map()
    assert m.shape == (262, 320)
    assert (m == Region.LEFT).sum() == 32 * 262 == (m == Region.RIGHT).sum()
    assert (m == Region.STOP).sum() == 256 * 6
    assert C.directive_mask().sum() == 2 * 32 * 262 + 256 * 6


def test_normalisation_hand_values():
    # u = floor(1000 x / 320), v = floor(1000 y / 262)
    assert C.canvas_to_normalized(np.array([0.0, 0.0])).tolist() == [0, 0]
    assert C.canvas_to_normalized(np.array([319.9, 261.9])).tolist() == [999, 999]
    assert C.canvas_to_normalized(np.array([100.0, 200.0])).tolist() == [312, 763]  # 312.5, 763.4
    # the RGB image's centre pixel (128, 128) sits at canvas (160, 128)
    assert C.rgb_to_normalized(np.array([128.0, 128.0])).tolist() == [500, 488]  # 500.0, 488.5
    np.testing.assert_allclose(C.normalized_to_canvas(np.array([500, 999])), [160.16, 261.869])
    np.testing.assert_allclose(C.normalized_to_rgb(np.array([500, 999])), [128.16, 261.869])


def test_normalised_round_trip_is_identity():
    uv = np.stack(np.meshgrid(np.arange(1000), np.arange(0, 1000, 7)), -1).reshape(-1, 2)
    assert np.array_equal(C.canvas_to_normalized(C.normalized_to_canvas(uv)), uv)


def test_pad_places_image_on_gray():
    rgb = np.random.default_rng(0).integers(0, 255, (256, 256, 3), dtype=np.uint8)
    out = C.pad(rgb)
    assert out.shape == (262, 320, 3) and out.dtype == np.uint8
    assert np.array_equal(out[:256, 32:288], rgb)
    assert np.all(out[:, :32] == PAD_GRAY) and np.all(out[:, 288:] == PAD_GRAY) and np.all(out[256:] == PAD_GRAY)
    with pytest.raises(ValueError, match="uint8 array of shape"):
        C.pad(rgb[:100])


def test_format_and_parse():
    assert format_coordinate((987, 50)) == "987, 050"
    assert format_coordinate(np.array([0, 999])) == "000, 999"
    assert parse_coordinate("987, 050") == (987, 50)
    assert parse_coordinate(" (12,3) ") == (12, 3)


@pytest.mark.parametrize("text", ["1000, 5", "abc", "1, 2, 3", "-1, 5", "", "5 5", "12.5, 3"])
def test_parse_rejects_malformed(text):
    with pytest.raises(ValueError, match="XXX, YYY"):
        parse_coordinate(text)


@pytest.mark.parametrize("coord", [(1000, 5), (-1, 3), (1.5, 2)])
def test_out_of_range_coordinates_rejected(coord):
    with pytest.raises(ValueError, match="000-999|integers"):
        format_coordinate(coord)


def test_canvas_rejects_pads_that_break_the_prompt_coordinates():
    with pytest.raises(ValueError, match="forward fallback"):
        Canvas(bottom_pad=10)
    with pytest.raises(ValueError, match="side_pad"):
        Canvas(side_pad=0)
    assert Canvas(bottom_pad=7).region(np.array(FORWARD_FALLBACK)) == Region.RGB


def test_every_rgb_point_decodes_to_the_rgb_region():
    # a waypoint 1.25 m ahead on the floor projects to v = 255.98: its cell centre must stay in the image
    c = Canvas()
    edge = np.array([[0.0, 255.98], [255.999, 255.999], [0.0, 0.0], [255.99, 0.0], [128.0, 255.9999]])
    grid = np.stack(np.meshgrid(np.linspace(0, 255.9999, 301), np.linspace(0, 255.9999, 301)), -1).reshape(-1, 2)
    for xy in (edge, grid):
        uv = c.rgb_to_normalized(xy)
        assert (c.region(uv) == Region.RGB).all()
    assert tuple(c.rgb_to_normalized(np.array([128.0, 255.98]))) == (500, 976)  # hand-checked: 1000 * 255.98 / 262 = 977 would be the STOP pad
    assert int(np.floor((976 + 0.5) * c.height / 1000)) == 255 and int(np.floor((977 + 0.5) * c.height / 1000)) == 256


@pytest.mark.parametrize("text", ["５００, ５００", "५००, ५००", "٥٠٠, ٥٠٠", "500, ５00"])
def test_parser_accepts_only_ascii_digits(text):
    with pytest.raises(ValueError, match="XXX, YYY"):
        parse_coordinate(text)


def test_the_scalar_region_of_one_coordinate_is_the_vectorised_one():
    for canvas in (Canvas(), Canvas(rgb_width=224, rgb_height=224, side_pad=20, bottom_pad=5)):
        u, v = np.meshgrid(np.arange(1000), np.arange(1000), indexing="ij")
        every = canvas.region(np.stack([u, v], axis=-1))
        rng = np.random.default_rng(0)
        for x, y in [(0, 500), (999, 500), (500, 999), (500, 970)] + [tuple(c) for c in rng.integers(0, 1000, (4000, 2))]:
            assert canvas.region_of((x, y)) == every[x, y]
        with pytest.raises(ValueError, match="integers in 000-999"):
            canvas.region_of((1000, 3))
        with pytest.raises(ValueError, match="integers in 000-999"):
            canvas.region_of((2.5, 3))
