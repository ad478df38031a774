"""The WOMD maps are complete (road edges, lane widths, links), so the importer derives nothing for them: the bank
is byte for byte the one every published WOMD figure was measured on."""

from __future__ import annotations

import pytest

from catbench.leaderboard.board import WOMD_BANK_SHA256

pytestmark = pytest.mark.womd


def test_nothing_is_derived_for_womd_and_the_bank_sha256_is_unchanged(womd_bank):
    assert womd_bank.manifest["derived"] == []
    assert womd_bank.sha256 == WOMD_BANK_SHA256
