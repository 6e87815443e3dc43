"""Renderers registered for tests only (RASTRAY_PLUGINS=rastray_testplugins): they exercise the
harness's failure paths with real processes — an abort, an exception, a hang — and give a
cheap numpy renderer whose output is exactly known."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from rastray.impls.base import Capabilities, Frame, Renderer, Settings, register
from rastray.scenes.features import ALL_FEATURES


@dataclass(frozen=True)
class ConstSettings(Settings):
    """==========  =====  =======  =============================
    value       float  0.25     the radiance of every pixel
    ==========  =====  =======  ============================="""
    value: float = 0.25


class _Base(Renderer):
    Settings = ConstSettings

    @classmethod
    def capabilities(cls):
        return Capabilities(features=frozenset(ALL_FEATURES), aovs=frozenset({"rgb"}))

    def setup(self, scene):
        self.w, self.h = scene.camera.width, scene.camera.height
        self.img = np.full((self.h, self.w, 3), self.settings.value, np.float32)
        return {"compile_s": 0.0}

    def render(self):
        self.out = self.img.copy()

    def frame(self):
        return Frame(rgb=self.out)


@register
class ConstantRenderer(_Base):
    name = "test_constant"


@register
class AbortRenderer(_Base):
    name = "test_abort"

    def render(self):
        os.abort()


@register
class RaiseRenderer(_Base):
    name = "test_raise"

    def render(self):
        raise RuntimeError("deliberate failure in render()")


@register
class HangRenderer(_Base):
    name = "test_hang"

    def render(self):
        time.sleep(3600)


@register
class SlowRenderer(_Base):
    """Takes RASTRAY_TEST_SLOW_S seconds (default 4) to set up: long enough to kill its worker."""
    name = "test_slow"

    def setup(self, scene):
        time.sleep(float(os.environ.get("RASTRAY_TEST_SLOW_S", "4")))
        return super().setup(scene)


@register
class NoMirrorRenderer(_Base):
    """Declares no mirrors: scenes with mirrors must become 'unsupported' rows."""
    name = "test_nomirror"

    @classmethod
    def capabilities(cls):
        return Capabilities(features=frozenset(ALL_FEATURES - {"mirror", "mirror_curved", "mirror_planar"}),
                            aovs=frozenset({"rgb"}))


@register
class UnavailableRenderer(_Base):
    """Cannot run here: every cell of it must be an 'unavailable' row naming the reason."""
    name = "test_unavailable"

    @classmethod
    def available(cls):
        return False, "deliberately unavailable (test plugin)"
