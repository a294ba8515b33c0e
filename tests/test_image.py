"""Tests of core.image: the sRGB curve, EXR / PNG round trips, the pure-Python PNG codec, errors."""

import os
import struct
import zlib

import numpy as np
import pytest

from core import image
from core.image import (
    ImageIOError,
    has_oiio,
    oiio_unavailable_reason,
    read_image,
    srgb_decode,
    srgb_encode,
    to_uint8,
    write_image,
)

needs_oiio = pytest.mark.skipif(not has_oiio(), reason=f"OpenImageIO unavailable: {oiio_unavailable_reason()}")


@pytest.fixture
def no_oiio(monkeypatch):
    """Make core.image behave as if OpenImageIO could not be imported."""
    monkeypatch.setattr(image, "has_oiio", lambda: False)


def _random_image(h=13, w=17, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((h, w, 3)), rng.random((h, w))


def _oiio_read_uint8(path):
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    pixels = inp.read_image(0, 0, 0, spec.nchannels, "uint8")
    names = tuple(spec.channelnames)
    inp.close()
    return np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels), names


# --------------------------------------------------------------------------
# sRGB
# --------------------------------------------------------------------------

@pytest.mark.parametrize("linear, encoded", [
    (0.0, 0.0),
    (1.0, 1.0),
    (0.0031308, 0.0031308 * 12.92),   # the knee: still on the linear segment
    (0.18, 0.461356),
    (0.5, 0.735357),
    (0.001, 0.01292),
])
def test_srgb_known_values(linear, encoded):
    assert srgb_encode(np.array(linear)) == pytest.approx(encoded, abs=1e-6)
    assert srgb_decode(np.array(encoded)) == pytest.approx(linear, abs=1e-6)


def test_srgb_pieces_meet_at_the_knee():
    below = srgb_encode(np.array(0.0031308 - 1e-9))
    above = srgb_encode(np.array(0.0031308 + 1e-9))
    assert abs(above - below) < 1e-7


def test_srgb_clamps_and_maps_nan_to_zero():
    out = srgb_encode(np.array([-0.5, np.nan, 2.0, np.inf, -np.inf]))
    np.testing.assert_array_equal(out, [0.0, 0.0, 1.0, 1.0, 0.0])


def test_srgb_round_trip():
    x = np.linspace(0.0, 1.0, 100001)
    np.testing.assert_allclose(srgb_decode(srgb_encode(x)), x, atol=1e-6, rtol=0)
    np.testing.assert_allclose(srgb_encode(srgb_decode(x)), x, atol=1e-6, rtol=0)


def test_srgb_keeps_float32_and_shape():
    x = np.full((2, 3, 3), 0.25, dtype=np.float32)
    assert srgb_encode(x).dtype == np.float32 and srgb_encode(x).shape == (2, 3, 3)
    assert srgb_decode(x).dtype == np.float32


def test_to_uint8_rounds_half_up_after_encoding():
    # 0.5 encodes to 187.52/255 and 0.18 to 117.65/255: truncation would give 187 and 117.
    np.testing.assert_array_equal(to_uint8(np.array([0.0, 0.18, 0.5, 1.0, 7.0, np.nan])),
                                  [0, 118, 188, 255, 255, 0])
    assert to_uint8(np.zeros((2, 2, 3))).dtype == np.uint8


# --------------------------------------------------------------------------
# OpenImageIO availability
# --------------------------------------------------------------------------

def test_oiio_reason_is_consistent():
    if has_oiio():
        assert oiio_unavailable_reason() is None
    else:
        assert isinstance(oiio_unavailable_reason(), str) and oiio_unavailable_reason()


def test_reason_given_when_oiio_switched_off(no_oiio):
    assert not image.has_oiio()
    assert isinstance(image.oiio_unavailable_reason(), str)


# --------------------------------------------------------------------------
# EXR
# --------------------------------------------------------------------------

@needs_oiio
def test_exr_round_trip_is_exact_with_alpha_and_hdr(tmp_path):
    rgb, alpha = _random_image()
    rgb = rgb * 50.0 - 5.0          # values > 1 and < 0 must survive
    rgb[0, 0] = [np.inf, 1e30, 1e-30]
    rgb = rgb.astype(np.float32)
    alpha = alpha.astype(np.float32)
    path = tmp_path / "x.exr"
    assert write_image(path, rgb, alpha) == str(path)
    back, back_alpha = read_image(path)
    assert back.dtype == np.float32 and back_alpha.dtype == np.float32
    np.testing.assert_array_equal(back, rgb)
    np.testing.assert_array_equal(back_alpha, alpha)


@needs_oiio
def test_exr_without_alpha_and_channel_names(tmp_path):
    import OpenImageIO as oiio

    rgb, _ = _random_image(4, 5)
    path = write_image(tmp_path / "rgb.exr", rgb.astype(np.float32))
    back, back_alpha = read_image(path)
    assert back_alpha is None
    np.testing.assert_array_equal(back, rgb.astype(np.float32))
    write_image(tmp_path / "rgba.exr", rgb, np.ones(rgb.shape[:2]))
    inp = oiio.ImageInput.open(str(tmp_path / "rgba.exr"))
    spec = inp.spec()
    inp.close()
    assert tuple(spec.channelnames) == ("R", "G", "B", "A")
    assert spec.format == oiio.TypeDesc("float")


@needs_oiio
def test_exr_nan_written_as_zero(tmp_path):
    rgb = np.full((2, 2, 3), 0.5)
    rgb[1, 0, 2] = np.nan
    back, _ = read_image(write_image(tmp_path / "n.exr", rgb))
    assert back[1, 0, 2] == 0.0 and back[0, 0, 0] == 0.5


def test_exr_without_oiio_explains_the_fix(tmp_path, no_oiio):
    rgb, _ = _random_image(2, 2)
    with pytest.raises(ImageIOError) as err:
        write_image(tmp_path / "x.exr", rgb)
    assert "OpenImageIO" in str(err.value) and "pip install openimageio" in str(err.value)
    assert ".png" in str(err.value)
    (tmp_path / "y.exr").write_bytes(b"not really")
    with pytest.raises(ImageIOError, match="pip install openimageio"):
        read_image(tmp_path / "y.exr")


# --------------------------------------------------------------------------
# PNG
# --------------------------------------------------------------------------

def _check_png_round_trip(tmp_path, name):
    rgb, alpha = _random_image()
    rgb[0, 0] = [2.0, -1.0, np.nan]             # clamped, clamped, NaN -> 0
    path = write_image(tmp_path / name, rgb, alpha)
    back, back_alpha = read_image(path)
    assert back.shape == rgb.shape and back.dtype == np.float32
    # 8 bits quantize the *encoded* value: the round trip is within half a step there.
    assert np.abs(srgb_encode(back.astype(np.float64)) - srgb_encode(rgb)).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_array_equal(to_uint8(back), to_uint8(rgb))
    np.testing.assert_array_equal(back[0, 0], [1.0, 0.0, 0.0])
    # alpha is straight and linear, not sRGB-encoded
    assert np.abs(back_alpha - alpha).max() <= 0.5 / 255 + 1e-6
    rgb_only, none = read_image(write_image(tmp_path / ("rgb_" + name), rgb))
    assert none is None
    np.testing.assert_array_equal(to_uint8(rgb_only), to_uint8(rgb))


@needs_oiio
def test_png_round_trip_with_oiio(tmp_path):
    _check_png_round_trip(tmp_path, "x.png")


def test_png_round_trip_without_oiio(tmp_path, no_oiio):
    _check_png_round_trip(tmp_path, "x.png")


@needs_oiio
def test_png_alpha_is_straight_and_unencoded(tmp_path):
    rgb = np.ones((1, 3, 3))
    alpha = np.array([[0.0, 0.5, 1.0]])
    path = write_image(tmp_path / "a.png", rgb, alpha)
    pixels, names = _oiio_read_uint8(path)
    assert names == ("R", "G", "B", "A")
    np.testing.assert_array_equal(pixels[0, :, 3], [0, 128, 255])   # not encoded: 0.5 -> 128, not 188
    np.testing.assert_array_equal(pixels[0, :, :3], 255)            # not premultiplied


@needs_oiio
@pytest.mark.parametrize("with_alpha", [False, True])
def test_fallback_png_writer_is_read_by_oiio(tmp_path, monkeypatch, with_alpha):
    rgb, alpha = _random_image(37, 29, seed=3)
    rgb[5:20] = rgb[5:6]            # identical rows make the "up" filter win somewhere
    rgb[:, 3:9] = 0.25              # flat runs make "sub" win somewhere
    alpha = alpha if with_alpha else None
    monkeypatch.setattr(image, "has_oiio", lambda: False)
    path = write_image(tmp_path / "fallback.png", rgb, alpha)
    monkeypatch.undo()
    pixels, _ = _oiio_read_uint8(path)
    expected = to_uint8(rgb)
    if with_alpha:
        expected = np.concatenate([expected, np.floor(alpha * 255 + 0.5).astype(np.uint8)[..., None]], axis=2)
    np.testing.assert_array_equal(pixels, expected)
    # the writer chose more than one filter type, so each is exercised above
    data = path and open(path, "rb").read()
    idat = zlib.decompress(_chunks(data)[b"IDAT"])
    row_bytes = 29 * (4 if with_alpha else 3) + 1
    filters = set(idat[::row_bytes])
    assert len(filters) >= 2 and filters <= {0, 1, 2}


def _chunks(data):
    """Chunk type -> body, checking every CRC like a strict decoder does."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    out, pos = {}, 8
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert zlib.crc32(kind + body) & 0xFFFFFFFF == crc, kind
        out[kind] = out.get(kind, b"") + body
        pos += 12 + length
    assert list(out)[0] == b"IHDR" and list(out)[-1] == b"IEND"
    return out


def test_fallback_png_chunks_and_crcs(tmp_path, no_oiio):
    rgb, alpha = _random_image(3, 4)
    data = open(write_image(tmp_path / "c.png", rgb, alpha), "rb").read()
    chunks = _chunks(data)
    w, h, depth, colour_type, _, _, interlace = struct.unpack(">IIBBBBB", chunks[b"IHDR"])
    assert (w, h, depth, colour_type, interlace) == (4, 3, 8, 6, 0)
    assert chunks[b"sRGB"] == b"\x00"


# --- the fallback decoder, against PNGs built by a slow reference encoder ---

def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def _reference_png(samples, colour_type, depth):
    """PNG bytes with row y filtered by type y % 5 (None, Sub, Up, Average, Paeth), loop by loop."""
    h, w, nch = samples.shape
    if depth == 16:
        raw = samples.astype(">u2").reshape(h, -1).view(np.uint8).reshape(h, -1)
    else:
        raw = samples.astype(np.uint8).reshape(h, -1)
    bpp = nch * depth // 8
    body = bytearray()
    for y in range(h):
        kind = y % 5
        body.append(kind)
        for i in range(raw.shape[1]):
            x = int(raw[y, i])
            a = int(raw[y, i - bpp]) if i >= bpp else 0
            b = int(raw[y - 1, i]) if y else 0
            c = int(raw[y - 1, i - bpp]) if (y and i >= bpp) else 0
            pred = [0, a, b, (a + b) // 2, _paeth(a, b, c)][kind]
            body.append((x - pred) & 0xFF)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour_type, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(body))) + chunk(b"IEND", b""))


@pytest.mark.parametrize("colour_type, nch, depth, levels", [
    (2, 3, 8, 256), (6, 4, 8, 256), (0, 1, 8, 256), (4, 2, 16, 65536),
    (2, 3, 8, 3),                 # few levels: many Paeth ties, whose order the spec fixes
])
def test_fallback_decoder_all_five_filters(tmp_path, monkeypatch, colour_type, nch, depth, levels):
    rng = np.random.default_rng(colour_type)
    top = 255 if depth == 8 else 65535
    samples = rng.integers(0, levels, size=(11, 9, nch)) * (top // (levels - 1))
    samples[4] = samples[3]       # some structure, so predictions are not all noise
    path = tmp_path / "ref.png"
    path.write_bytes(_reference_png(samples, colour_type, depth))
    monkeypatch.setattr(image, "has_oiio", lambda: False)
    rgb, alpha = read_image(path)
    colour = samples[..., [0, 1, 2]] if nch >= 3 else np.repeat(samples[..., :1], 3, axis=2)
    np.testing.assert_allclose(srgb_encode(rgb.astype(np.float64)) * top, colour, atol=top * 1e-6)
    if nch in (2, 4):
        np.testing.assert_allclose(alpha * top, samples[..., -1], atol=top * 1e-6)
    else:
        assert alpha is None
    if has_oiio():  # the reference encoder itself is checked by an independent decoder
        monkeypatch.undo()
        rgb_oiio, alpha_oiio = read_image(path)
        np.testing.assert_allclose(rgb_oiio, rgb, atol=1e-5)


@needs_oiio
def test_fallback_decoder_reads_oiio_pngs(tmp_path, monkeypatch):
    # libpng picks filters adaptively (Average and Paeth included) on smooth images
    y, x = np.mgrid[0:40, 0:50] / 50.0
    rgb = np.stack([x, y, x * y], axis=-1)
    path = write_image(tmp_path / "oiio.png", rgb, 1.0 - x)
    with_oiio = read_image(path)
    monkeypatch.setattr(image, "has_oiio", lambda: False)
    without = read_image(path)
    np.testing.assert_allclose(without[0], with_oiio[0], atol=1e-6)
    np.testing.assert_allclose(without[1], with_oiio[1], atol=1e-6)


def test_fallback_decoder_rejects_a_bad_crc(tmp_path, no_oiio):
    path = write_image(tmp_path / "ok.png", np.full((4, 4, 3), 0.5))
    data = bytearray(open(path, "rb").read())
    data[-20] ^= 0xFF  # inside the IDAT data
    bad = tmp_path / "bad.png"
    bad.write_bytes(bytes(data))
    with pytest.raises(ImageIOError, match="CRC"):
        read_image(bad)


# --------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------

def test_image_io_error_is_an_os_error():
    assert issubclass(ImageIOError, OSError)


@pytest.mark.parametrize("ext", [".png", ".exr"])
def test_missing_directory_is_named_not_created(tmp_path, ext):
    missing = tmp_path / "no" / "such"
    with pytest.raises(ImageIOError) as err:
        write_image(missing / ("x" + ext), np.zeros((2, 2, 3)))
    assert str(missing) in str(err.value)
    assert not missing.exists()


def test_unknown_extension_lists_the_supported_ones(tmp_path):
    path = tmp_path / "x.jpg"
    with pytest.raises(ImageIOError) as err:
        write_image(path, np.zeros((2, 2, 3)))
    assert str(path) in str(err.value) and ".png" in str(err.value) and ".exr" in str(err.value)
    with pytest.raises(ImageIOError, match=r"\.png"):
        read_image(tmp_path / "noext")


def test_missing_file(tmp_path):
    path = tmp_path / "nothing.png"
    with pytest.raises(ImageIOError) as err:
        read_image(path)
    assert "no such file" in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize("rgb, alpha, field", [
    (np.zeros((2, 2)), None, "rgb"),
    (np.zeros((2, 2, 4)), None, "rgb"),
    (np.zeros((0, 2, 3)), None, "rgb"),
    (np.zeros((2, 2, 3), dtype=np.uint8), None, "rgb"),
    (np.zeros((2, 2, 3)), np.zeros((2, 3)), "alpha"),
    (np.zeros((2, 2, 3)), np.zeros((2, 2, 1)), "alpha"),
])
def test_bad_arrays_name_the_field(tmp_path, rgb, alpha, field):
    with pytest.raises(ValueError, match=field):
        write_image(tmp_path / "x.png", rgb, alpha)
    assert not os.path.exists(tmp_path / "x.png")
