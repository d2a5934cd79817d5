import os

from manilong_ms import vulkan


def test_lavapipe_is_selected_without_a_gpu_driver(tmp_path, monkeypatch):
    icd_dir = tmp_path / "icd.d"
    icd_dir.mkdir()
    lvp = icd_dir / "lvp_icd.json"
    lvp.write_text("{}")
    monkeypatch.setattr(vulkan, "ICD_DIRS", [icd_dir])
    monkeypatch.setattr(vulkan, "LAVAPIPE_ICD", lvp)
    monkeypatch.setattr(vulkan, "_render_nodes", lambda: [])
    monkeypatch.delenv("VK_ICD_FILENAMES", raising=False)
    monkeypatch.delenv("VK_DRIVER_FILES", raising=False)
    assert vulkan.select_vulkan_driver() == str(lvp)
    assert os.environ["VK_ICD_FILENAMES"] == str(lvp)


def test_a_gpu_driver_is_left_alone(tmp_path, monkeypatch):
    icd_dir = tmp_path / "icd.d"
    icd_dir.mkdir()
    (icd_dir / "nvidia_icd.json").write_text("{}")
    (icd_dir / "lvp_icd.json").write_text("{}")
    monkeypatch.setattr(vulkan, "ICD_DIRS", [icd_dir])
    monkeypatch.delenv("VK_ICD_FILENAMES", raising=False)
    monkeypatch.delenv("VK_DRIVER_FILES", raising=False)
    assert vulkan.select_vulkan_driver() is None
    assert "VK_ICD_FILENAMES" not in os.environ


def test_a_user_choice_is_kept(monkeypatch):
    monkeypatch.setenv("VK_ICD_FILENAMES", "/custom/icd.json")
    assert vulkan.select_vulkan_driver() == "/custom/icd.json"
