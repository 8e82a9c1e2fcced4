//! `examples/python/flatland_pb2.py` is generated from `flatland.proto`
//! (`python3 -m grpc_tools.protoc -I proto --python_out=examples/python
//! proto/flatland.proto`) and committed, so a Python client needs no
//! compiler. This test fails when it goes stale: the schema the module
//! carries (its serialized FileDescriptorProto) must be the one this crate
//! compiles, message by message and field by field.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_proto::keys::FILE_DESCRIPTOR_SET;
use prost::Message;
use prost_types::{DescriptorProto, EnumDescriptorProto, FileDescriptorProto, FileDescriptorSet};

/// The bytes of a Python bytes literal's body (the escapes protoc writes:
/// `\xNN`, octal `\NNN`, `\n`, `\r`, `\t`, `\\`, `\'`, `\"`).
fn unescape(body: &str) -> Vec<u8> {
    let b = body.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] != b'\\' {
            out.push(b[i]);
            i += 1;
            continue;
        }
        let c = b[i + 1];
        i += 2;
        match c {
            b'x' => {
                let hex = std::str::from_utf8(&b[i..i + 2]).unwrap();
                out.push(u8::from_str_radix(hex, 16).unwrap());
                i += 2;
            }
            b'0'..=b'7' => {
                let mut v = u32::from(c - b'0');
                let mut n = 1;
                while n < 3 && i < b.len() && (b'0'..=b'7').contains(&b[i]) {
                    v = v * 8 + u32::from(b[i] - b'0');
                    i += 1;
                    n += 1;
                }
                out.push(u8::try_from(v).unwrap());
            }
            b'n' => out.push(b'\n'),
            b'r' => out.push(b'\r'),
            b't' => out.push(b'\t'),
            other => out.push(other),
        }
    }
    out
}

/// The module's schema.
fn python_module_schema() -> FileDescriptorProto {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/python/flatland_pb2.py"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let start = text
        .find("AddSerializedFile(b'")
        .expect("no serialized file")
        + 20;
    let end = start + text[start..].find("')").expect("unterminated bytes");
    FileDescriptorProto::decode(unescape(&text[start..end]).as_slice()).unwrap()
}

/// What a client sees of a message: its fields (name, number, label,
/// type, type name), nested messages and enums, in order.
fn shape_of_message(m: &DescriptorProto, out: &mut Vec<String>, scope: &str) {
    let name = format!("{scope}.{}", m.name());
    for f in &m.field {
        out.push(format!(
            "{name}.{} = {} {:?} {:?} {} oneof {:?}",
            f.name(),
            f.number(),
            f.label(),
            f.r#type(),
            f.type_name(),
            f.oneof_index
        ));
    }
    for o in &m.oneof_decl {
        out.push(format!("{name} oneof {}", o.name()));
    }
    for e in &m.enum_type {
        shape_of_enum(e, out, &name);
    }
    for n in &m.nested_type {
        shape_of_message(n, out, &name);
    }
    out.push(format!("{name} end"));
}

fn shape_of_enum(e: &EnumDescriptorProto, out: &mut Vec<String>, scope: &str) {
    for v in &e.value {
        out.push(format!(
            "{scope}.{}.{} = {}",
            e.name(),
            v.name(),
            v.number()
        ));
    }
}

fn shape(f: &FileDescriptorProto) -> Vec<String> {
    let mut out = vec![format!("package {} syntax {}", f.package(), f.syntax())];
    for m in &f.message_type {
        shape_of_message(m, &mut out, "");
    }
    for e in &f.enum_type {
        shape_of_enum(e, &mut out, "");
    }
    out
}

#[test]
fn the_python_module_carries_the_schema_this_crate_compiles() {
    let set = FileDescriptorSet::decode(FILE_DESCRIPTOR_SET).unwrap();
    let ours = set
        .file
        .iter()
        .find(|f| f.name() == "flatland.proto")
        .expect("flatland.proto in the set");
    let theirs = python_module_schema();
    let (a, b) = (shape(ours), shape(&theirs));
    let missing: Vec<_> = a.iter().filter(|l| !b.contains(l)).collect();
    let extra: Vec<_> = b.iter().filter(|l| !a.contains(l)).collect();
    assert!(
        missing.is_empty() && extra.is_empty() && a == b,
        "examples/python/flatland_pb2.py is stale: regenerate it with \
         `python3 -m grpc_tools.protoc -I proto --python_out=examples/python proto/flatland.proto`.\n\
         in the schema, not the module: {missing:#?}\nin the module, not the schema: {extra:#?}"
    );
    assert!(a.iter().any(|l| l.starts_with(".PlannerLoad.")));
}

#[test]
fn unescaping_reads_protocs_escapes() {
    assert_eq!(
        unescape(r#"a\x0e\n\'\\\"\001"#),
        b"a\x0e\n'\\\"\x01".to_vec()
    );
}
