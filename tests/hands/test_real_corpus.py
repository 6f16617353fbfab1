"""The real two-view recording converted to a CORPUS_FORMAT demo is accepted by the corpus reader."""

import numpy as np
import pytest
from hands import real_corpus

from storage.corpus import check_media, scan_demo


@pytest.mark.real
def test_handpose3d_demo_folder_reads_back(tmp_path):
    if not real_corpus.HANDPOSE3D.is_dir():
        pytest.skip(f"real data not available: {real_corpus.HANDPOSE3D} is absent")
    demo_dir = real_corpus.write_demo(tmp_path)
    assert not any(p.is_symlink() for p in demo_dir.iterdir())
    demo = scan_demo(tmp_path, demo_dir.name)
    assert check_media(demo) >= 370
    cams = real_corpus.cameras()
    for view in real_corpus.VIEWS:
        # the reader converts "cm" to metres: the same camera as real_corpus.cameras()
        np.testing.assert_allclose(demo.T_world_camera[view][:3, 3], cams[view].T_world_camera[:3, 3], atol=1e-9)
        np.testing.assert_allclose(demo.K[view], cams[view].K)
