"""Frame readers: conversion to grey, round trips through every format, laziness, bad files."""

from __future__ import annotations

import pickle
from pathlib import Path

import imageio.v2 as iio2
import imageio.v3 as iio
import numpy as np
import pytest
import tifffile
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shearseg.errors import InputError
from shearseg.imaging.io import (
    FrameReadError,
    FrameSource,
    ImageFolderSource,
    PimsSource,
    TiffStackSource,
    VideoSource,
    open_frames,
    to_gray_float,
    write_frames,
)
from shearseg.imaging.io._png import PngFormatError, decode_grey_png, png_unfilter_py
from shearseg.imaging.io._png import png_unfilter as _png_unfilter
from shearseg.imaging.io.folder import _plain_grey_png

SHAPE = (24, 40)


@pytest.fixture
def stack(rng) -> np.ndarray:
    """Six random uint16 frames."""
    return rng.integers(0, 65536, size=(6, *SHAPE), dtype=np.uint16)


def write_png_folder(folder: Path, frames: np.ndarray, numbers=None) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    numbers = range(len(frames)) if numbers is None else numbers
    paths = []
    for n, f in zip(numbers, frames, strict=True):
        paths.append(folder / f"frame_{n}.png")
        iio.imwrite(paths[-1], f)
    return paths


# ------------------------------------------------------------------------ to_gray_float


class TestToGrayFloat:
    def test_integer_dtypes_scaled_by_their_max(self):
        out = to_gray_float(np.array([[0, 51, 255]], dtype=np.uint8))
        np.testing.assert_allclose(out, [[0.0, 0.2, 1.0]], rtol=1e-7)
        assert out.dtype == np.float32
        out16 = to_gray_float(np.array([[0, 65535]], dtype=np.uint16))
        np.testing.assert_array_equal(out16, [[0.0, 1.0]])

    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    def test_every_sample_value_exact(self, dtype):
        # the compiled fast path against numpy's float32 division and the float64 path, on
        # every value of the dtype, bit for bit (also through a strided single-channel view)
        from shearseg.imaging.io._convert import unit_float, unit_float_py

        values = np.arange(np.iinfo(dtype).max + 1, dtype=np.int64)
        grey = values.astype(dtype).reshape(-1, 256)
        want = (values / float(np.iinfo(dtype).max)).astype(np.float32).reshape(grey.shape)
        for got in (unit_float(grey), unit_float_py(grey), to_gray_float(grey),
                    to_gray_float(np.stack([grey, grey[::-1]], axis=-1)[..., :1])):
            assert got.dtype == np.float32 and got.shape == grey.shape
            np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
        assert unit_float(grey[:, ::3]).tobytes() == want[:, ::3].tobytes()

    def test_signed_integers_clipped_at_zero(self):
        out = to_gray_float(np.array([[-5, 32767]], dtype=np.int16))
        np.testing.assert_array_equal(out, [[0.0, 1.0]])

    def test_bool_and_float(self):
        np.testing.assert_array_equal(to_gray_float(np.array([[True, False]])), [[1.0, 0.0]])
        np.testing.assert_array_equal(to_gray_float(np.array([[0.25]])), [[0.25]])

    def test_rgb_uses_luma_weights(self):
        rgb = np.zeros((1, 3, 3), dtype=np.uint8)
        rgb[0, 0, 0] = rgb[0, 1, 1] = rgb[0, 2, 2] = 255
        np.testing.assert_allclose(to_gray_float(rgb), [[0.299, 0.587, 0.114]], rtol=1e-6)

    def test_rgba_alpha_ignored_and_single_channel(self):
        rgba = np.full((2, 2, 4), 255, dtype=np.uint8)
        rgba[..., 3] = 0
        np.testing.assert_allclose(to_gray_float(rgba), np.ones((2, 2)), rtol=1e-6)
        np.testing.assert_array_equal(to_gray_float(np.zeros((2, 3, 1))), np.zeros((2, 3)))

    @given(
        hnp.arrays(
            dtype=st.sampled_from([np.uint8, np.uint16, np.int16, np.int32, np.bool_]),
            shape=st.sampled_from([(3, 4), (2, 5, 3), (4, 2, 4), (1, 1, 1)]),
        )
    )
    def test_invariants(self, image):
        out = to_gray_float(image)
        assert out.dtype == np.float32 and out.shape == image.shape[:2]
        assert np.all((out >= 0.0) & (out <= 1.0))
        if image.ndim == 2 and image.dtype == np.uint8:  # exact for 8-bit grey
            np.testing.assert_array_equal(np.rint(out * 255).astype(np.uint8), image)

    @pytest.mark.parametrize(
        "bad, words",
        [
            (np.zeros((2, 3, 5)), "shape"),
            (np.zeros((2, 2, 2, 2)), "shape"),
            (np.array([[0.5, 1.5]]), "[0, 1]"),
            (np.array([[np.nan]]), "NaN"),
            (np.array([["a"]]), "dtype"),
            (np.zeros((0, 4)), "empty"),
        ],
    )
    def test_bad_images_raise_naming_file_and_frame(self, bad, words):
        with pytest.raises(FrameReadError) as info:
            to_gray_float(bad, where="run1/f.png", frame=7)
        msg = str(info.value)
        assert "run1/f.png" in msg and "frame 7" in msg and words in msg
        assert info.value.frame == 7 and isinstance(info.value, InputError)


# ------------------------------------------------------------------------ folders


class TestImageFolder:
    def test_png_round_trip_natural_order(self, tmp_path, stack):
        numbers = [0, 1, 2, 10, 11, 100]  # lexical order would put 10, 100 before 2
        write_png_folder(tmp_path, stack, numbers)
        src = open_frames(tmp_path, fps=450.0, px_per_mm=10.0)
        assert isinstance(src, ImageFolderSource)
        assert len(src) == 6 and src.shape == SHAPE
        assert src.frame_index.tolist() == numbers
        assert src.fps == 450.0 and src.px_per_mm == 10.0
        for k in range(6):
            np.testing.assert_array_equal(src[k], (stack[k] / 65535.0).astype(np.float32))

    def test_uint8_rgb_and_hidden_files(self, tmp_path, rng):
        rgb = rng.integers(0, 256, size=(3, *SHAPE, 3), dtype=np.uint8)
        write_png_folder(tmp_path, rgb)
        (tmp_path / ".frame_99.png.part").write_bytes(b"partial")  # skipped: hidden
        (tmp_path / "notes.txt").write_text("not an image")  # skipped: not an image
        src = open_frames(tmp_path)
        assert len(src) == 3
        expected = (rgb.astype(float) / 255) @ np.array([0.299, 0.587, 0.114])
        np.testing.assert_allclose(src[1], expected[1], atol=1e-6)

    def test_gap_in_the_numbering_is_reported(self, tmp_path, stack, caplog):
        write_png_folder(tmp_path, stack[:5], [0, 1, 2, 4, 7])
        with caplog.at_level("WARNING", logger="shearseg"):
            src = open_frames(tmp_path)
        assert src.missing_frames.tolist() == [3, 5, 6]
        assert "3 frame number(s) missing" in caplog.text
        assert src.frame_index.tolist() == [0, 1, 2, 4, 7]

    def test_names_without_numbers_use_positions(self, tmp_path, stack):
        for name, f in zip("bca", stack[:3], strict=True):
            iio.imwrite(tmp_path / f"{name}.png", f)
        src = open_frames(tmp_path)
        assert src.frame_index.tolist() == [0, 1, 2]
        np.testing.assert_array_equal(src[0], (stack[2] / 65535.0).astype(np.float32))  # a.png

    def test_tiff_files_and_glob(self, tmp_path, stack):
        for k, f in enumerate(stack):
            tifffile.imwrite(tmp_path / f"img{k:03d}.tif", f)
        src = open_frames(tmp_path / "img*.tif")
        assert len(src) == 6
        np.testing.assert_array_equal(src[5], (stack[5] / 65535.0).astype(np.float32))
        with pytest.raises(InputError, match="no file matches"):
            open_frames(tmp_path / "nothing*.png")

    def test_single_image_file(self, tmp_path, stack):
        path = write_png_folder(tmp_path, stack[:1])[0]
        src = open_frames(path)
        assert len(src) == 1 and src.shape == SHAPE

    def test_corrupt_frame_in_the_middle_names_file_and_frame(self, tmp_path, stack):
        paths = write_png_folder(tmp_path, stack)
        paths[3].write_bytes(paths[3].read_bytes()[:40])  # truncated PNG
        src = open_frames(tmp_path)
        assert len(src) == 6  # nothing dropped silently
        np.testing.assert_array_equal(src[4], (stack[4] / 65535.0).astype(np.float32))
        with pytest.raises(FrameReadError) as info:
            src[3]
        assert "frame_3.png" in str(info.value) and "frame 3" in str(info.value)
        assert info.value.frame == 3 and info.value.path == str(paths[3])
        # iteration reaches the bad frame and raises there, after the good ones
        seen = []
        with pytest.raises(FrameReadError):
            for frame in src:
                seen.append(frame)
        assert len(seen) == 3

    def test_frame_of_another_shape_raises(self, tmp_path, stack):
        paths = write_png_folder(tmp_path, stack[:3])
        iio.imwrite(paths[2], np.zeros((5, 5), dtype=np.uint8))
        src = open_frames(tmp_path)
        with pytest.raises(FrameReadError, match=r"frame_2\.png: frame 2: frame shape \(5, 5\)"):
            src[2]

    def test_unreadable_first_frame_fails_at_open(self, tmp_path):
        (tmp_path / "frame_0.png").write_bytes(b"not a png at all")
        with pytest.raises(FrameReadError, match=r"frame_0\.png: frame 0"):
            open_frames(tmp_path)


# ------------------------------------------------------------------------ PNG decoding


class TestPngDecoder:
    """Grey 8/16-bit PNGs go through imagecodecs' decoder; every other PNG through Pillow."""

    @staticmethod
    def _pillow(path):
        from PIL import Image

        with Image.open(path) as im:
            im.load()
            return np.asarray(im)

    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    def test_grey_pngs_decode_bit_identical_to_pillow(self, tmp_path, rng, dtype):
        from PIL import Image

        hi = np.iinfo(dtype).max
        frames = [rng.integers(0, hi + 1, (37, 53), dtype=dtype),  # noise (filter: none/sub)
                  np.add.outer(np.arange(37), 3 * np.arange(53)).astype(dtype),  # ramps (Paeth)
                  np.full((37, 53), hi, dtype), np.zeros((1, 1), dtype)]
        paths = []
        for i, f in enumerate(frames):
            paths.append(tmp_path / f"frame_{i}.png")
            iio.imwrite(paths[-1], f)
        for level in (0, 9):  # stored and best-compressed
            paths.append(tmp_path / f"frame_{len(paths)}.png")
            Image.fromarray(frames[0]).save(paths[-1], compress_level=level)
        for path in paths:
            data = path.read_bytes()
            assert _plain_grey_png(data)
            src = ImageFolderSource([path])
            raw = src._read(0)
            ref = self._pillow(path)
            assert raw.dtype == ref.dtype == dtype and raw.shape == ref.shape
            np.testing.assert_array_equal(raw, ref)
            np.testing.assert_array_equal(src[0], to_gray_float(ref))

    def test_only_plain_grey_pngs_take_the_fast_decoder(self, tmp_path, rng):
        from PIL import Image

        grey = rng.integers(0, 256, (8, 9), dtype=np.uint8)
        cases = {
            "grey8": (Image.fromarray(grey), {}, True),
            "grey16": (Image.fromarray(grey.astype(np.uint16) * 257), {}, True),
            "rgb": (Image.fromarray(np.dstack([grey] * 3)), {}, False),
            "palette": (Image.fromarray(grey).convert("P"), {}, False),
            "bilevel": (Image.fromarray(grey > 128), {}, False),
            "transparent": (Image.fromarray(grey), {"transparency": 7}, False),
        }
        for name, (im, kw, fast) in cases.items():
            path = tmp_path / f"{name}.png"
            im.save(path, **kw)
            assert _plain_grey_png(path.read_bytes()) is fast, name
            # either way the frame is what the general reader gives
            np.testing.assert_array_equal(ImageFolderSource([path])[0],
                                          to_gray_float(iio.imread(path, plugin="pillow")))
        assert not _plain_grey_png(b"")
        assert not _plain_grey_png(b"not a png at all, but long enough to have a header")

    def test_png_cut_in_its_image_data_names_file_and_frame(self, tmp_path, rng):
        paths = write_png_folder(tmp_path, rng.integers(0, 256, (2, 40, 60), dtype=np.uint8))
        data = paths[1].read_bytes()
        paths[1].write_bytes(data[:len(data) * 2 // 3])  # IDAT cut: the fast decoder's error
        assert _plain_grey_png(paths[1].read_bytes())
        src = open_frames(tmp_path)
        with pytest.raises(FrameReadError, match=r"frame_1\.png: frame 1: cannot read frame"):
            src[1]

    @pytest.mark.parametrize("content, why", [
        (b"", "the file is empty \\(0 bytes\\)"),
        (b"hello, not an image\n", "not a PNG file \\(it starts with b'hello, n'"),
    ])
    def test_png_that_is_no_png_is_named_so_not_by_the_reader(self, tmp_path, rng, content,
                                                               why):
        # the header read (the first frame) and the frame read (a later one) both say what
        # is wrong with the file, not which of Pillow's internals failed on it
        paths = write_png_folder(tmp_path, rng.integers(0, 256, (2, 40, 60), dtype=np.uint8))
        paths[1].write_bytes(content)
        read = rf"frame_1\.png: frame 1: cannot read frame: {why}"
        with pytest.raises(FrameReadError, match=read):
            open_frames(tmp_path)[1]
        with pytest.raises(FrameReadError, match=rf"cannot read image header: {why}"):
            _ = ImageFolderSource([paths[1]]).shape

    def test_tiff_that_is_no_tiff_is_named_so(self, tmp_path):
        path = tmp_path / "movie.tif"
        path.write_bytes(b"hi\n")
        with pytest.raises(FrameReadError, match=r"not a TIFF file \(it starts with b'hi\\n'"):
            open_frames(path)


def _png_bytes(samples, filters, level=6, interlace=0):
    """A grey PNG of ``samples`` (uint8 or uint16, rows x cols) written with the given row
    filter types (cycled over the rows), by the specification's formulas: the decoders are
    checked against Pillow on files whose every filter type is known."""
    import struct
    import zlib

    depth = 16 if samples.dtype == np.uint16 else 8
    raw = samples.astype(">u2").view(np.uint8) if depth == 16 else samples
    raw = raw.reshape(samples.shape[0], -1).astype(int)
    bpp = depth // 8
    out = bytearray()
    for i, row in enumerate(raw):
        ft = filters[i % len(filters)]
        up = raw[i - 1] if i else np.zeros_like(row)
        enc = []
        for j, x in enumerate(row):
            a = row[j - bpp] if j >= bpp else 0
            b = up[j]
            c = up[j - bpp] if j >= bpp else 0
            p = a + b - c
            paeth = (a if abs(p - a) <= abs(p - b) and abs(p - a) <= abs(p - c)
                     else (b if abs(p - b) <= abs(p - c) else c))
            pred = (0, a, b, (a + b) // 2, paeth)[ft]
            enc.append((x - pred) % 256)
        out += bytes([ft, *enc])

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body)))

    ihdr = struct.pack(">IIBBBBB", samples.shape[1], samples.shape[0], depth, 0, 0, 0, interlace)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"tEXt", b"k\x00v")
            + chunk(b"IDAT", zlib.compress(bytes(out), level)) + chunk(b"IEND", b""))


class TestFastPngDecoder:
    """``_png.decode_grey_png``: libdeflate and the compiled unfilter, against Pillow."""

    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    def test_every_filter_type_decodes_bit_identical_to_pillow(self, tmp_path, rng, dtype):
        import io

        from PIL import Image

        hi = np.iinfo(dtype).max
        samples = rng.integers(0, hi + 1, (23, 31), dtype=dtype)
        samples[5:12] = np.add.outer(np.arange(7), 40 * np.arange(31)).astype(dtype)  # ramps
        for filters in ([0], [1], [2], [3], [4], [4, 3, 2, 1, 0], [1, 4, 4, 2]):
            data = _png_bytes(samples, filters)
            with Image.open(io.BytesIO(data)) as im:
                im.load()
                ref = np.asarray(im)
            out = decode_grey_png(data)
            assert out.dtype == dtype and out.shape == samples.shape
            np.testing.assert_array_equal(out, ref)
            np.testing.assert_array_equal(out, samples)

    def test_unfilter_kernel_matches_the_reference(self, rng):
        def png_unfilter(raw, rows, stride, bpp):
            # read-only, as the decoder passes it (np.frombuffer of the inflated bytes): a
            # writable array is another numba signature, a second compile on a clean machine
            return _png_unfilter(np.frombuffer(raw.tobytes(), np.uint8), rows, stride, bpp)

        for bpp in (1, 2):
            rows, stride = 9, 14 * bpp
            raw = rng.integers(0, 256, rows * (stride + 1)).astype(np.uint8)
            raw[::stride + 1] = rng.integers(0, 5, rows)  # the filter types
            np.testing.assert_array_equal(png_unfilter(raw, rows, stride, bpp),
                                          png_unfilter_py(raw, rows, stride, bpp))
            raw[0] = 5  # no such filter type
            assert png_unfilter(raw, rows, stride, bpp).size == 0
            assert png_unfilter_py(raw, rows, stride, bpp).size == 0
        # runs of Paeth rows (unfiltered four at a time, as a wavefront) between other filters,
        # for rows narrower and wider than the wavefront
        for stride in (1, 2, 3, 4, 5, 8, 37):
            rows = 15
            raw = rng.integers(0, 256, rows * (stride + 1)).astype(np.uint8)
            raw[::stride + 1] = [4, 4, 4, 4, 4, 1, 4, 4, 4, 4, 2, 4, 4, 4, 4]
            np.testing.assert_array_equal(png_unfilter(raw, rows, stride, 1),
                                          png_unfilter_py(raw, rows, stride, 1))
        # runs of 32 or more Paeth rows (32 at a time, the rows as the lanes of a vector; rows
        # of 40 bytes and more also move 8 x 8 bytes at a time, at every byte alignment)
        for stride in (1, 2, 5, 31, 32, 33, 39, 40, 41, 47, 48, 70, 203):
            rows = 75
            raw = rng.integers(0, 256, rows * (stride + 1)).astype(np.uint8)
            types = np.full(rows, 4)
            types[[0, 33, 71]] = [2, 1, 3]  # blocks at rows 1-32 and 34-65, then 4 and 1 rows
            raw[::stride + 1] = types
            np.testing.assert_array_equal(png_unfilter(raw, rows, stride, 1),
                                          png_unfilter_py(raw, rows, stride, 1))
        # runs of 12-31 Paeth rows: one block with idle lanes (its rows past a multiple of 8
        # moved byte by byte), the last one ending at the image's last row
        for stride in (1, 7, 39, 40, 41, 64, 203):
            runs = [12, 13, 16, 17, 23, 24, 31, 11, 20]
            rows = sum(runs) + len(runs) - 1
            raw = rng.integers(0, 256, rows * (stride + 1)).astype(np.uint8)
            types = np.full(rows, 4)
            types[np.cumsum(np.array(runs[:-1]) + 1) - 1] = rng.integers(0, 4, len(runs) - 1)
            raw[::stride + 1] = types
            np.testing.assert_array_equal(png_unfilter(raw, rows, stride, 1),
                                          png_unfilter_py(raw, rows, stride, 1))

    def test_other_pngs_are_left_to_the_general_decoders(self, rng):
        samples = rng.integers(0, 256, (6, 7), dtype=np.uint8)
        assert decode_grey_png(_png_bytes(samples, [0], interlace=1)) is None
        assert decode_grey_png(b"GIF89a and more than thirty-three bytes of data") is None

    def test_damaged_pngs_raise(self, rng):
        data = bytearray(_png_bytes(rng.integers(0, 256, (20, 30), dtype=np.uint8), [4]))
        with pytest.raises(PngFormatError, match="cut short|ends inside"):
            decode_grey_png(bytes(data[:len(data) - 30]))
        bad = bytearray(data)
        bad[-20] ^= 0xFF  # a byte of the image data: the IDAT CRC no longer holds
        with pytest.raises(PngFormatError, match="CRC"):
            decode_grey_png(bytes(bad))
        bad = bytearray(data)
        bad[42] ^= 0xFF  # the tEXt chunk's text (ancillary): skipped, as libpng does
        np.testing.assert_array_equal(decode_grey_png(bytes(bad)), decode_grey_png(bytes(data)))


# ------------------------------------------------------------------------ TIFF stacks


class TestTiffStack:
    def test_round_trip_lazy_and_picklable(self, tmp_path, stack):
        path = tmp_path / "stack.tif"
        tifffile.imwrite(path, stack)
        src = open_frames(path, fps=100.0)
        assert isinstance(src, TiffStackSource)
        assert len(src) == 6 and src.shape == SHAPE and src.fps == 100.0
        for k in (0, 5, 2):
            np.testing.assert_array_equal(src[k], (stack[k] / 65535.0).astype(np.float32))
        clone = pickle.loads(pickle.dumps(src[1:5]))
        assert clone.frame_index.tolist() == [1, 2, 3, 4]
        np.testing.assert_array_equal(clone[2], src[3])
        src.close()
        np.testing.assert_array_equal(src[1], clone[0])  # reopened after close

    def test_imagej_stack(self, tmp_path, stack):
        path = tmp_path / "ij.tif"
        tifffile.imwrite(path, stack, imagej=True)
        src = open_frames(path)
        assert len(src) == 6
        np.testing.assert_array_equal(src[4], (stack[4] / 65535.0).astype(np.float32))

    @pytest.mark.parametrize("imagej", [False, True])
    def test_truncated_stack_keeps_its_length_and_names_missing_frames(
        self, tmp_path, stack, imagej
    ):
        path = tmp_path / "cut.tif"
        tifffile.imwrite(path, stack, imagej=imagej)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        src = open_frames(path)
        assert len(src) == 6  # recorded in the file's metadata
        good = bad = 0
        for k in range(6):
            try:
                frame = src[k]
            except FrameReadError as exc:
                assert "cut.tif" in str(exc) and f"frame {k}" in str(exc)
                bad += 1
            else:
                np.testing.assert_array_equal(frame, (stack[k] / 65535.0).astype(np.float32))
                good += 1
        assert bad >= 1 and good >= 1

    def test_truncated_plain_tiff_without_metadata_reports_a_lost_frame(self, tmp_path, stack):
        path = tmp_path / "plain.tif"
        with tifffile.TiffWriter(path) as tw:  # no shape metadata: the count is unknown
            for f in stack:
                tw.write(f, metadata=None)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        src = open_frames(path)
        assert 1 <= len(src) <= 6
        with pytest.raises(FrameReadError, match=r"plain\.tif: frame \d+: page missing"):
            src[len(src) - 1]

    @pytest.mark.parametrize("layout", ["shaped", "imagej", "pages", "one", "series", "plain",
                                        "zlib", "tiled", "big-endian", "rgb"])
    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    def test_contiguous_stacks_read_by_offset_give_tifffiles_values(self, tmp_path, rng,
                                                                     layout, dtype):
        """Stacks stored as one block are read by offset, others page by page; the values
        are tifffile's either way, for every frame, in any order, also after pickling."""
        info = np.iinfo(dtype)
        shape = (7, *SHAPE, 3) if layout == "rgb" else (7, *SHAPE)
        data = rng.integers(0, int(info.max) + 1, size=shape, dtype=dtype)
        path = tmp_path / f"{layout}.tif"
        if layout == "pages":  # one write per frame into one series, as a recorder streams
            with tifffile.TiffWriter(path) as tw:
                for f in data:
                    tw.write(f, contiguous=True, photometric="minisblack")
        elif layout == "plain":  # no shape metadata: the layout is not known without parsing
            with tifffile.TiffWriter(path) as tw:
                for f in data:
                    tw.write(f, metadata=None)
        elif layout == "series":  # one shaped series per frame, each page's IFD before its data
            with tifffile.TiffWriter(path) as tw:
                for f in data:
                    tw.write(f, contiguous=False)
        elif layout == "one":  # a single frame
            data = data[:1]
            tifffile.imwrite(path, data[0])
        else:
            kw = {"shaped": {}, "imagej": {"imagej": True}, "zlib": {"compression": "zlib"},
                  "tiled": {"tile": (16, 16)}, "big-endian": {"byteorder": ">"},
                  "rgb": {"photometric": "rgb"}}[layout]
            tifffile.imwrite(path, data, **kw)
        src = open_frames(path)
        # big-endian: byte-swapped on reading, except single bytes
        by_offset = layout in ("shaped", "imagej", "pages", "one", "rgb") or (
            layout == "big-endian" and dtype == np.uint8)
        assert (src._block is not None) == by_offset
        assert len(src) == len(data)
        with tifffile.TiffFile(path) as tif:
            for k in [k for k in (3, 0, 6, 1, 5, 2, 4) if k < len(data)]:  # any order
                np.testing.assert_array_equal(src[k], to_gray_float(tif.pages[k].asarray()))
        clone = pickle.loads(pickle.dumps(src[-1:]))
        np.testing.assert_array_equal(clone[0], src[len(data) - 1])
        assert (clone.parent._block is not None) == by_offset
        src.close()

    def test_stack_cut_after_it_was_opened(self, tmp_path, stack):
        """Frames read by offset from a file that shrank meanwhile: an error naming the file
        and the frame, never a partial frame."""
        path = tmp_path / "shrunk.tif"
        tifffile.imwrite(path, stack)
        src = open_frames(path)
        assert src._block is not None
        np.testing.assert_array_equal(src[5], to_gray_float(stack[5]))
        offset, stride = src._block[:2]
        with open(path, "r+b") as fh:
            fh.truncate(offset + 3 * stride + 10)
        np.testing.assert_array_equal(src[2], to_gray_float(stack[2]))
        for k in (3, 5):
            with pytest.raises(FrameReadError, match=rf"shrunk\.tif: frame {k}: .*truncated"):
                src[k]
        src.close()

    def test_page_data_past_end_of_file(self, tmp_path, stack):
        path = tmp_path / "one.tif"
        tifffile.imwrite(path, stack[0])
        data = path.read_bytes()
        with tifffile.TiffFile(path) as tif:
            start = tif.pages[0].dataoffsets[0]
        # keep the header and IFD (tifffile writes them first) but cut the pixel data
        path.write_bytes(data[: start + 10])
        try:
            src = open_frames(path)
        except FrameReadError as exc:  # acceptable: the file itself is rejected, named
            assert "one.tif" in str(exc)
        else:
            with pytest.raises(FrameReadError, match=r"one\.tif: frame 0"):
                src[0]


# ------------------------------------------------------------------------ video and pims


def _smooth_movie(n: int = 8) -> np.ndarray:
    """Frames with a smooth gradient (codecs reproduce them well), shifted 4 px per frame."""
    yy, xx = np.mgrid[0:48, 0:64]
    base = 128 + 80 * np.sin(2 * np.pi * xx / 64) * np.cos(np.pi * yy / 48)
    return np.stack([np.roll(base, 4 * k, axis=1) for k in range(n)]).astype(np.uint8)


class TestVideo:
    def test_mp4_round_trip(self, tmp_path):
        movie = _smooth_movie()
        path = tmp_path / "m.mp4"
        with iio2.get_writer(path, fps=25, codec="libx264", quality=10,
                             macro_block_size=16, ffmpeg_log_level="error") as w:
            for f in movie:
                w.append_data(np.repeat(f[..., None], 3, axis=2))
        src = open_frames(path, px_per_mm=5.0)
        assert isinstance(src, VideoSource)
        assert len(src) == 8 and src.shape == (48, 64)
        assert src.fps == pytest.approx(25.0) and src.px_per_mm == 5.0
        for k in (0, 5, 2, 7):  # random access, backwards too
            err = np.abs(src[k].astype(float) * 255 - movie[k]).mean()
            assert err < 3.0  # grey levels; lossy codec at high quality
        assert open_frames(path, fps=450.0).fps == 450.0  # the recording rate overrides
        src.close()

    @pytest.mark.parametrize("name, codec", [("m.avi", "mjpeg"), ("m.mkv", "libx264"),
                                             ("m.webm", "libvpx"), ("m.mp4", "libx264")])
    def test_truncated_video_never_loses_frames_silently(self, tmp_path, name, codec):
        movie = _smooth_movie(30)
        path = tmp_path / name
        with iio2.get_writer(path, fps=25, codec=codec, macro_block_size=16,
                             ffmpeg_log_level="error") as w:
            for f in movie:
                w.append_data(f)
        whole = open_frames(path)
        assert len(whole) == 30 and sum(1 for _ in whole) == 30  # no false alarm
        whole.close()
        data = path.read_bytes()
        for frac in (0.6, 0.9):
            cut = tmp_path / f"cut{int(frac * 10)}{path.suffix}"
            cut.write_bytes(data[: int(len(data) * frac)])
            try:
                src = open_frames(cut)
            except FrameReadError as exc:  # e.g. an MP4 without its index
                assert cut.name in str(exc)
                continue
            assert len(src) >= 30 * 0.97 - 1  # the recorded length is kept
            with pytest.raises(FrameReadError) as info:
                for _ in src:
                    pass
            assert cut.name in str(info.value) and f"frame {info.value.frame}" in str(info.value)
            src.close()

    def test_pims_reader_wrapper(self, tmp_path, stack):
        path = tmp_path / "stack.tif"
        tifffile.imwrite(path, stack)
        src = PimsSource(path, fps=30.0)
        assert len(src) == 6 and src.shape == SHAPE and src.fps == 30.0
        np.testing.assert_array_equal(src[3], (stack[3] / 65535.0).astype(np.float32))
        clone = pickle.loads(pickle.dumps(src))
        np.testing.assert_array_equal(clone[3], src[3])


# ------------------------------------------------------------------------ the interface


class TestInterface:
    @pytest.fixture
    def src(self, tmp_path, stack) -> FrameSource:
        write_png_folder(tmp_path, stack, [10, 11, 12, 13, 14, 15])
        return open_frames(tmp_path)

    def test_slices_are_lazy_and_keep_frame_numbers(self, src, monkeypatch):
        calls = []
        original = type(src)._read

        def counting(self, k):
            calls.append(k)
            return original(self, k)

        monkeypatch.setattr(type(src), "_read", counting)
        sub = src[1:5][::2]
        assert calls == []  # nothing read by slicing
        assert len(sub) == 2 and sub.frame_index.tolist() == [11, 13]
        assert sub.shape == src.shape and sub.name == src.name
        np.testing.assert_array_equal(sub[1], src[3])
        assert calls == [3, 3]
        assert src[[0, -1]].frame_index.tolist() == [10, 15]
        assert src[np.array([True, False] * 3)].frame_index.tolist() == [10, 12, 14]

    def test_reading_and_slicing_cost_nothing_per_frame_of_the_movie(self):
        """A frame of a 10^12-frame source with the default numbering is read, and a chunk
        sliced out of it, without building the frame numbers or positions of the whole movie
        (np.arange(10^12) would not fit in memory; per frame of a 10^6-frame movie it cost
        more than reading the frame)."""

        class Huge(FrameSource):
            shape, fps, px_per_mm, name = SHAPE, None, None, "huge"

            def __len__(self) -> int:
                return 10**12

            def _read(self, k: int) -> np.ndarray:
                if k == 7:  # a bad frame: the error still names its number
                    return np.zeros((3, 3), dtype=np.uint8)
                return np.full(SHAPE, k % 256, dtype=np.uint8)

        src = Huge()
        last = 10**12 - 1
        np.testing.assert_array_equal(src[last], to_gray_float(np.full(SHAPE, last % 256,
                                                                         dtype=np.uint8)))
        start = 5 * 10**11
        chunk = src[start:start + 500]
        assert len(chunk) == 500 and chunk.frame_index[[0, -1]].tolist() == [start, start + 499]
        np.testing.assert_array_equal(chunk[3], src[start + 3])
        with pytest.raises(FrameReadError, match=r"huge: frame 7: frame shape"):
            src[7]

    def test_indexing_errors(self, src):
        np.testing.assert_array_equal(src[-1], src[5])
        with pytest.raises(IndexError, match="out of range"):
            src[6]
        with pytest.raises(IndexError, match="out of range"):
            src[[0, 9]]
        with pytest.raises(TypeError):
            src[1.5]

    def test_iteration_and_repr(self, src):
        frames = list(src)
        assert len(frames) == 6 and all(f.shape == SHAPE and f.dtype == np.float32 for f in frames)
        assert "frames=6" in repr(src) and "(24, 40)" in repr(src)

    def test_open_existing_source_and_overrides(self, src):
        assert open_frames(src) is src
        view = open_frames(src, fps=90.0, px_per_mm=4.0)
        assert (view.fps, view.px_per_mm, len(view)) == (90.0, 4.0, 6)
        assert src.fps is None  # the original is untouched

    def test_write_frames_round_trip_and_refuses_to_mix_runs(self, src, tmp_path):
        out = tmp_path / "copy"
        files = write_frames(src, out, bit_depth=16, progress=False)
        assert [f.name for f in files][0] == "frame_000010.png"
        back = open_frames(out)
        assert back.frame_index.tolist() == src.frame_index.tolist()
        np.testing.assert_allclose(back[2], src[2], atol=0.5 / 65535 + 1e-7)
        with pytest.raises(InputError, match="already holds 6 image file"):
            write_frames(src[:2], out, progress=False)
        write_frames(src[:2], out, overwrite=True, progress=False)
        assert len(open_frames(out)) == 2


# ------------------------------------------------------------------------ bad input


class TestBadInput:
    def test_missing_path(self, tmp_path):
        with pytest.raises(InputError, match=r"nope\.tif: frame source not found"):
            open_frames(tmp_path / "nope.tif")

    def test_unsupported_suffix(self, tmp_path):
        path = tmp_path / "frames.xyz"
        path.write_text("x")
        with pytest.raises(InputError, match=r"frames\.xyz: unsupported frame source '\.xyz'"):
            open_frames(path)

    def test_empty_folder(self, tmp_path):
        with pytest.raises(InputError, match="no image files found"):
            open_frames(tmp_path)

    @pytest.mark.parametrize("name, value", [("fps", -450.0), ("px_per_mm", 0.0)])
    def test_bad_scales(self, tmp_path, stack, name, value):
        write_png_folder(tmp_path, stack[:1])
        with pytest.raises(InputError, match=f"{name} = {value!r}: must be positive"):
            open_frames(tmp_path, **{name: value})

    def test_not_a_path(self):
        with pytest.raises(InputError, match="expected a path or a FrameSource"):
            open_frames(42)  # type: ignore[arg-type]

    def test_garbage_tiff_and_video(self, tmp_path):
        for name in ("junk.tif", "junk.avi"):
            (tmp_path / name).write_bytes(b"\x00garbage" * 10)
            with pytest.raises(FrameReadError, match=name.replace(".", r"\.")):
                open_frames(tmp_path / name)

    def test_frame_read_error_pickles(self):
        err = pickle.loads(pickle.dumps(FrameReadError("a.tif", 3, "broken")))
        assert (err.path, err.frame, str(err)) == ("a.tif", 3, "a.tif: frame 3: broken")


# --- issue 13.16: stray files in a frames folder; the camera from synth.json -------------------


def _write_png(path, value=10):
    import imageio.v3 as iio

    iio.imwrite(path, np.full((4, 6), value, dtype=np.uint8))


def test_stray_files_in_a_frames_folder_are_left_out_and_named(tmp_path, caplog):
    import logging

    from shearseg.imaging.io import open_frames

    for i in range(1, 6):
        _write_png(tmp_path / f"frame_{i:06d}.png", 10 * i)
    _write_png(tmp_path / "background.png")
    _write_png(tmp_path / "frame_000005 (copy).png")
    with caplog.at_level(logging.WARNING, logger="shearseg"):
        src = open_frames(tmp_path)
    # before: 7 frames, numbered by position because the copy repeats the number 5
    assert len(src) == 5 and src.frame_index.tolist() == [1, 2, 3, 4, 5]
    assert sorted(f.name for f in src.left_out) == ["background.png", "frame_000005 (copy).png"]
    assert "2 file(s) left out" in caplog.text and "background.png" in caplog.text
    assert "frame_#.png" in caplog.text


def test_a_folder_of_one_pattern_keeps_every_file(tmp_path):
    from shearseg.imaging.io import open_frames

    for name in ("a.png", "b.png"):  # no numbers: no pattern to prefer
        _write_png(tmp_path / name)
    assert len(open_frames(tmp_path)) == 2 and open_frames(tmp_path).left_out == []


def test_synth_json_gives_fps_and_scale_unless_given(tmp_path):
    import json

    from shearseg.errors import InputError
    from shearseg.imaging.io import open_frames

    for i in range(3):
        _write_png(tmp_path / f"frame_{i}.png")
    assert open_frames(tmp_path).fps is None
    (tmp_path / "synth.json").write_text(json.dumps({"fps": 450.0, "px_per_mm": 10.0}))
    src = open_frames(tmp_path)
    assert (src.fps, src.px_per_mm) == (450.0, 10.0)
    assert open_frames(tmp_path, fps=100.0).fps == 100.0  # what is given wins
    (tmp_path / "synth.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="synth.json: expected a JSON object"):
        open_frames(tmp_path)


def test_a_folder_read_in_order_has_the_next_files_read_ahead(tmp_path, monkeypatch):
    """Frames read one after another ask the kernel for the next READ_AHEAD_FILES files, each
    once; a jump (random access, a worker's next chunk) asks for nothing; the frames are the
    same; a pickled source starts afresh."""
    import os

    from shearseg.imaging.io import folder

    for i in range(10):
        _write_png(tmp_path / f"frame_{i:06d}.png", 10 * i)
    plain = [open_frames(tmp_path)[k] for k in range(10)]
    asked: list[str] = []
    real = os.posix_fadvise

    def spy(fd, offset, length, advice):
        if advice == os.POSIX_FADV_WILLNEED:
            asked.append(os.path.basename(os.readlink(f"/proc/self/fd/{fd}")))
        return real(fd, offset, length, advice)

    monkeypatch.setattr(folder.os, "posix_fadvise", spy)
    monkeypatch.setattr(folder, "READ_AHEAD_FILES", 3)
    src = open_frames(tmp_path)
    got = [src[k] for k in (0, 1, 2, 3)]
    assert asked == [f"frame_{j:06d}.png" for j in (2, 3, 4, 5, 6)]  # 1 -> 2..4, 2 -> 5, 3 -> 6
    asked.clear()
    got.append(src[7])  # a jump: nothing asked for
    assert asked == []
    got += [src[8], src[9]]  # in order again: up to the last file, never past it
    assert asked == ["frame_000009.png"]
    for a, b in zip(got, [plain[k] for k in (0, 1, 2, 3, 7, 8, 9)], strict=True):
        np.testing.assert_array_equal(a, b)
    fresh = open_frames(tmp_path)
    _ = [fresh[k] for k in range(4)]
    asked.clear()
    again = pickle.loads(pickle.dumps(fresh))
    again[4]  # a worker's copy starts afresh (its first read is not "in order")
    assert asked == []
    fresh[4]  # the original goes on in order
    assert asked == ["frame_000007.png"]
    asked.clear()
    monkeypatch.setattr(folder, "READ_AHEAD_FILES", 0)
    off = open_frames(tmp_path)
    _ = [off[k] for k in range(4)]
    assert asked == []
