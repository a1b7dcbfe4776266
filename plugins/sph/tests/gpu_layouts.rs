//! The GPU passes' WGSL against the Rust side: every composed pass module parses and
//! validates (naga, the front end wgpu 30 uses), and every struct the CPU writes or reads
//! has, in every module that declares it, the size and the members (names, offsets, sizes)
//! of its Rust mirror in `gpu/uniforms.rs`. Needs no GPU.

use noctiluca_sph::gpu::{mirrored_structs, shader_sources};
use std::collections::BTreeSet;

/// WGSL structs that live on the GPU only.
const GPU_ONLY: &[&str] = &["Rows", "Clamped"];

fn parse(pass: &str, source: &str) -> naga::Module {
    naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{pass}: {}", e.emit_to_string(source)))
}

/// A member type as `WgslType` spells it: scalars, vectors, struct names; `atomic<u32>` as
/// `u32` (the CPU sees the bits).
fn spelling(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
    let scalar = |s: naga::Scalar| match (s.kind, s.width) {
        (naga::ScalarKind::Float, 4) => "f32".to_string(),
        (naga::ScalarKind::Uint, 4) => "u32".to_string(),
        (naga::ScalarKind::Sint, 4) => "i32".to_string(),
        other => format!("{other:?}"),
    };
    let t = &module.types[ty];
    match &t.inner {
        naga::TypeInner::Scalar(s) | naga::TypeInner::Atomic(s) => scalar(*s),
        naga::TypeInner::Vector { size, scalar: s } => {
            format!("vec{}<{}>", *size as u8, scalar(*s))
        }
        naga::TypeInner::Struct { .. } => t.name.clone().unwrap_or_default(),
        other => format!("{other:?}"),
    }
}

#[test]
fn every_pass_module_parses_and_validates() {
    let sources = shader_sources();
    assert!(!sources.is_empty());
    for (pass, source) in &sources {
        let module = parse(pass, source);
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{pass}: {}", e.emit_to_string(source)));
        assert!(!module.entry_points.is_empty(), "{pass} has no entry point");
    }
}

#[test]
fn every_uniform_struct_matches_its_wgsl_layout() {
    let mirrors = mirrored_structs();
    let mut checked = BTreeSet::new();
    for (pass, source) in shader_sources() {
        let module = parse(pass, &source);
        for (_, ty) in module.types.iter() {
            let (Some(name), naga::TypeInner::Struct { members, span }) = (&ty.name, &ty.inner)
            else {
                continue;
            };
            let Some(rust) = mirrors.iter().find(|m| m.name == name) else {
                assert!(
                    GPU_ONLY.contains(&name.as_str()),
                    "{pass}: WGSL struct {name} has no Rust mirror in gpu/uniforms.rs"
                );
                continue;
            };
            assert_eq!(
                *span as usize, rust.size,
                "{pass}: size of {name} (WGSL vs Rust)"
            );
            let wgsl: Vec<(&str, usize, usize, String)> = members
                .iter()
                .map(|m| {
                    (
                        m.name.as_deref().unwrap_or("<unnamed>"),
                        m.offset as usize,
                        module.types[m.ty].inner.size(module.to_ctx()) as usize,
                        spelling(&module, m.ty),
                    )
                })
                .collect();
            let rust_members: Vec<(&str, usize, usize, String)> = rust
                .members
                .iter()
                .map(|m| (m.name, m.offset, m.size, m.wgsl_type.to_string()))
                .collect();
            assert_eq!(
                wgsl, rust_members,
                "{pass}: members (name, offset, size, type) of {name}, WGSL left, Rust right"
            );
            checked.insert(rust.name);
        }
    }
    for m in &mirrors {
        assert!(
            checked.contains(m.name),
            "the Rust mirror {} has no WGSL struct in any pass module",
            m.name
        );
    }
}

#[test]
fn workgroup_sizes_are_defined_once_in_rust() {
    // The WGSL files use WG, SCAN_WG and SCAN_BLOCK but never define them: the composed
    // module has exactly one definition of each, prepended by gpu/shader.rs.
    for (pass, source) in shader_sources() {
        for name in ["WG", "SCAN_WG", "SCAN_BLOCK"] {
            let defs = source.matches(&format!("const {name}: u32 =")).count();
            assert_eq!(defs, 1, "{pass}: {defs} definitions of {name}");
        }
    }
}
