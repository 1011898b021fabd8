"""The generated tactile Panda: taxel collision shapes and a light camera mount."""

import xml.etree.ElementTree as ET

from maniskill_tactile.robot.tactile_panda import generated_urdf_path


def test_urdf_has_taxel_fingers_and_box_camera_mount():
    root = ET.parse(generated_urdf_path()).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    for finger in ("panda_leftfinger", "panda_rightfinger"):
        geometries = [c.find("geometry")[0].tag for c in links[finger].findall("collision")]
        assert geometries.count("box") == 45 and geometries.count("sphere") == 5
    camera_visual = links["camera_link"].find("visual/geometry")[0]
    assert camera_visual.tag == "box"
