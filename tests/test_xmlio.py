"""Safe XML reading: entity bombs, external entities and oversized files are refused by name."""
import xml.etree.ElementTree as ET

import pytest

from pipeline import xmlio
from pipeline.record import AnnotationError

BILLION_LAUGHS = b"""<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<vehicle_info><frame id="0" action="&lol9;"/></vehicle_info>
"""


def write(tmp_path, name, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_billion_laughs_is_refused(tmp_path):
    p = write(tmp_path, "bomb_vehicle.xml", BILLION_LAUGHS)
    with pytest.raises(AnnotationError, match="refused unsafe XML") as e:
        xmlio.read_xml(p)
    assert e.value.path == str(p)


def test_external_entity_is_refused_and_not_read(tmp_path):
    secret = write(tmp_path, "secret.txt", b"TOP-SECRET-CONTENT")
    p = write(tmp_path, "xxe_attributes.xml", (
        f'<?xml version="1.0"?><!DOCTYPE p [<!ENTITY xxe SYSTEM "file://{secret}">]>'
        '<ped_attributes><pedestrian id="&xxe;"/></ped_attributes>').encode())
    with pytest.raises(AnnotationError, match="refused unsafe XML") as e:
        xmlio.read_xml(p)
    assert "TOP-SECRET" not in str(e.value) and e.value.path == str(p)


def test_external_dtd_is_refused(tmp_path):
    p = write(tmp_path, "dtd.xml", b'<?xml version="1.0"?><!DOCTYPE a SYSTEM "http://example.invalid/a.dtd"><a/>')
    with pytest.raises(AnnotationError, match="refused unsafe XML"):
        xmlio.read_xml(p)


def test_file_above_the_size_limit_is_refused_before_reading(tmp_path):
    p = write(tmp_path, "big.xml", b"<a>" + b" " * 2000 + b"</a>")
    with pytest.raises(AnnotationError, match=r"file is 2007 bytes, above the 1000-byte limit") as e:
        xmlio.read_xml(p, max_bytes=1000)
    assert e.value.path == str(p)
    assert xmlio.read_xml(p, max_bytes=5000).tag == "a"


@pytest.mark.parametrize(
    "data, reason",
    [
        (b'<?xml version="1.0" encoding="no-such-codec"?><a/>', "unknown encoding"),
        (b"<a>\xff\xfe</a>", "malformed XML"),
        (b"", "malformed XML"),
        (b"<a><b></a>", "malformed XML"),
    ],
)
def test_undecodable_or_broken_files(tmp_path, data, reason):
    p = write(tmp_path, "bad.xml", data)
    with pytest.raises(AnnotationError, match=reason) as e:
        xmlio.read_xml(p)
    assert str(e.value).startswith(str(p))


def test_missing_file(tmp_path):
    with pytest.raises(AnnotationError, match="missing annotation file"):
        xmlio.read_xml(tmp_path / "nope.xml")


def test_attribute_helpers(tmp_path):
    el = ET.fromstring('<box frame="3" big="3000000000" xtl="1.5" bad="x" inf="inf"/>')
    assert xmlio.attr_int(tmp_path, el, "frame", "box") == 3
    assert xmlio.attr_float(tmp_path, el, "xtl", "box") == 1.5
    for name, reason in [("big", "out of range"), ("bad", "not an integer"), ("none", "missing attribute")]:
        with pytest.raises(AnnotationError, match=f"box: .*{reason}"):
            xmlio.attr_int(tmp_path, el, name, "box")
    with pytest.raises(AnnotationError, match="not finite"):
        xmlio.attr_float(tmp_path, el, "inf", "box")
    with pytest.raises(AnnotationError, match="empty or inverted"):
        xmlio.check_box(tmp_path, [10.0, 0.0, 10.0, 5.0], "box")
