//! What Rust and WGSL share, checked against the composed shaders (tests
//! only): naga's module of a kernel holds every struct's member offsets and
//! every constant's value, so a `Gpu*` struct or a constant that drifts from
//! its WGSL twin fails a test instead of corrupting a render.

use super::shaders::{KernelSource, ShaderDef, compose, module_as_kernel};
use wgpu::naga;

/// A struct's layout: its size and its named members (name, offset, size);
/// members whose name starts with `_` are padding and left out.
#[derive(Debug, PartialEq, Eq)]
pub struct StructLayout {
    pub size: usize,
    pub members: Vec<(String, usize, usize)>,
}

/// The layout of a Rust struct: `rust_layout!(Type { field, other = "wgsl_name" })`
/// lists its non-padding fields (a WGSL name where it differs); the size
/// catches fields left out of the list.
#[macro_export]
macro_rules! rust_layout {
    ($ty:ty { $($field:ident $(= $wgsl:literal)?),* $(,)? }) => {{
        fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize {
            std::mem::size_of::<F>()
        }
        $crate::gpu::reflect::StructLayout {
            size: std::mem::size_of::<$ty>(),
            members: vec![$((
                [$($wgsl,)? stringify!($field)][0].to_string(),
                std::mem::offset_of!($ty, $field),
                size_of_field(|s: &$ty| &s.$field),
            )),*],
        }
    }};
}

/// A composed kernel to read layouts and constants from.
pub struct Reflected {
    module: naga::Module,
}

impl Reflected {
    pub fn compose(kernel: &KernelSource, defs: &[ShaderDef]) -> Self {
        let module =
            compose(kernel, defs).unwrap_or_else(|e| panic!("composing {}: {e:#}", kernel.path));
        Reflected { module }
    }

    /// The module of shaders/`path` composed on its own (its items keep
    /// their names: look them up with `import_path` None).
    pub fn module(path: &str, defs: &[ShaderDef]) -> Self {
        let kernel = module_as_kernel(path).unwrap_or_else(|| panic!("no shader module {path}"));
        Self::compose(&kernel, defs)
    }

    /// The layout of struct `name` of the module imported as `import_path`
    /// (None: the kernel's own).
    pub fn struct_layout(&self, import_path: Option<&str>, name: &str) -> StructLayout {
        let wanted = decorated(import_path, name);
        let (members, span) = self
            .module
            .types
            .iter()
            .find_map(|(_, ty)| match &ty.inner {
                naga::TypeInner::Struct { members, span } if ty.name.as_ref() == Some(&wanted) => {
                    Some((members, *span))
                }
                _ => None,
            })
            .unwrap_or_else(|| panic!("no struct {name} in {import_path:?}"));
        let gctx = self.module.to_ctx();
        StructLayout {
            size: span as usize,
            members: members
                .iter()
                .filter_map(|m| {
                    let name = m.name.clone().unwrap_or_default();
                    let size = self.module.types[m.ty].inner.size(gctx) as usize;
                    (!name.starts_with('_')).then_some((name, m.offset as usize, size))
                })
                .collect(),
        }
    }

    /// The value of integer constant `name` of the module imported as
    /// `import_path` (None: the kernel's own).
    pub fn constant(&self, import_path: Option<&str>, name: &str) -> u64 {
        let wanted = decorated(import_path, name);
        let constant = self
            .module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_ref() == Some(&wanted))
            .unwrap_or_else(|| panic!("no constant {name} in {import_path:?}"))
            .1;
        match self.module.global_expressions[constant.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => v as u64,
            naga::Expression::Literal(naga::Literal::I32(v)) if v >= 0 => v as u64,
            ref other => panic!("constant {name} is not a non-negative integer: {other:?}"),
        }
    }

    /// Checks each `(name, value)` against the WGSL constant of that name.
    pub fn assert_constants(&self, import_path: Option<&str>, constants: &[(&str, u64)]) {
        for &(name, value) in constants {
            assert_eq!(
                self.constant(import_path, name),
                value,
                "constant {name} of {import_path:?}: WGSL (left) and Rust (right) differ"
            );
        }
    }
}

/// `(stringify!(NAME), NAME as u64)` for each constant named.
#[macro_export]
macro_rules! rust_constants {
    ($($name:ident),* $(,)?) => {
        [$((stringify!($name), $name as u64)),*]
    };
}

fn decorated(import_path: Option<&str>, name: &str) -> String {
    naga_oil::compose::Composer::decorated_name(import_path, name)
}
