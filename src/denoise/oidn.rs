//! Intel Open Image Denoise 2.x, loaded at run time with libloading so one
//! binary works with and without it. Where it is found: `CAUSTIC_OIDN_LIB`
//! (the library file, or the folder holding it), the system's
//! `libOpenImageDenoise.so.2`, or the `oidn/lib` folder of an installed
//! `pyoidn` Python package.
//!
//! The "RT" filter runs in HDR mode on the linear radiance with albedo and
//! normal; the auxiliary images are prefiltered once per call and the main
//! filter is told so (`cleanAux`). The default device is OIDN's choice (its
//! CUDA device where one exists, else the CPU). Filters are created once and
//! reused while the image size stays the same.

use crate::film::FilmSnapshot;
use crate::output::Image;
use anyhow::{Context, Result, bail};
use libloading::Library;
use std::ffi::{CStr, CString, c_char, c_void};
use std::path::{Path, PathBuf};

type Handle = *mut c_void;

const DEVICE_TYPE_DEFAULT: i32 = 0;
const FORMAT_FLOAT3: i32 = 3;

/// OIDN's quality setting.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Quality {
    Fast,
    #[default]
    Balanced,
    High,
}

impl Quality {
    fn code(self) -> i32 {
        match self {
            Quality::Fast => 4,
            Quality::Balanced => 5,
            Quality::High => 6,
        }
    }

    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "fast" => Quality::Fast,
            "balanced" => Quality::Balanced,
            "high" => Quality::High,
            _ => bail!("OIDN quality must be fast, balanced or high, not `{s}`"),
        })
    }
}

struct Api {
    new_device: unsafe extern "C" fn(i32) -> Handle,
    commit_device: unsafe extern "C" fn(Handle),
    get_device_int: unsafe extern "C" fn(Handle, *const c_char) -> i32,
    release_device: unsafe extern "C" fn(Handle),
    get_device_error: unsafe extern "C" fn(Handle, *mut *const c_char) -> i32,
    new_buffer: unsafe extern "C" fn(Handle, usize) -> Handle,
    get_buffer_data: unsafe extern "C" fn(Handle) -> *mut c_void,
    release_buffer: unsafe extern "C" fn(Handle),
    new_filter: unsafe extern "C" fn(Handle, *const c_char) -> Handle,
    set_filter_image:
        unsafe extern "C" fn(Handle, *const c_char, Handle, i32, usize, usize, usize, usize, usize),
    set_filter_bool: unsafe extern "C" fn(Handle, *const c_char, bool),
    set_filter_int: unsafe extern "C" fn(Handle, *const c_char, i32),
    commit_filter: unsafe extern "C" fn(Handle),
    execute_filter: unsafe extern "C" fn(Handle),
    release_filter: unsafe extern "C" fn(Handle),
}

/// A loaded OIDN library with a committed device.
pub struct Oidn {
    api: Api,
    device: Handle,
    path: PathBuf,
    cache: Option<Filters>,
    _library: Library,
}

// The device is used from one thread at a time (`&mut self` to denoise).
unsafe impl Send for Oidn {}

fn candidates() -> Vec<PathBuf> {
    const NAME: &str = "libOpenImageDenoise.so.2";
    if let Some(p) = std::env::var_os("CAUSTIC_OIDN_LIB") {
        let p = PathBuf::from(p);
        return vec![if p.is_dir() { p.join(NAME) } else { p }];
    }
    let mut out = vec![PathBuf::from(NAME)];
    let probe = std::process::Command::new("python3")
        .args([
            "-c",
            "import os, pyoidn; print(os.path.dirname(pyoidn.__file__))",
        ])
        .output();
    if let Ok(o) = probe
        && o.status.success()
    {
        let dir = String::from_utf8_lossy(&o.stdout).trim().to_string();
        out.push(Path::new(&dir).join("oidn/lib").join(NAME));
    }
    out
}

impl Oidn {
    /// Loads the library from the first place that has it.
    pub fn load() -> Result<Self> {
        let mut errors = Vec::new();
        for path in candidates() {
            match Self::load_from(&path) {
                Ok(o) => return Ok(o),
                Err(e) => errors.push(format!("{}: {e:#}", path.display())),
            }
        }
        bail!("Intel OIDN is not available ({})", errors.join("; "))
    }

    pub fn load_from(path: &Path) -> Result<Self> {
        // SAFETY: loading OIDN runs its initialisers, which have no preconditions.
        let library = unsafe { Library::new(path) }.context("cannot load the library")?;
        macro_rules! sym {
            ($name:literal) => {
                // SAFETY: the signature is OIDN 2's C API for this symbol.
                *unsafe { library.get(concat!($name, "\0").as_bytes()) }
                    .with_context(|| format!("missing {}", $name))?
            };
        }
        let api = Api {
            new_device: sym!("oidnNewDevice"),
            commit_device: sym!("oidnCommitDevice"),
            get_device_int: sym!("oidnGetDeviceInt"),
            release_device: sym!("oidnReleaseDevice"),
            get_device_error: sym!("oidnGetDeviceError"),
            new_buffer: sym!("oidnNewBuffer"),
            get_buffer_data: sym!("oidnGetBufferData"),
            release_buffer: sym!("oidnReleaseBuffer"),
            new_filter: sym!("oidnNewFilter"),
            set_filter_image: sym!("oidnSetFilterImage"),
            set_filter_bool: sym!("oidnSetFilterBool"),
            set_filter_int: sym!("oidnSetFilterInt"),
            commit_filter: sym!("oidnCommitFilter"),
            execute_filter: sym!("oidnExecuteFilter"),
            release_filter: sym!("oidnReleaseFilter"),
        };
        // SAFETY: plain C calls on a handle OIDN just returned.
        let device = unsafe { (api.new_device)(DEVICE_TYPE_DEFAULT) };
        if device.is_null() {
            bail!("oidnNewDevice failed");
        }
        let oidn = Oidn {
            api,
            device,
            path: path.to_path_buf(),
            cache: None,
            _library: library,
        };
        unsafe { (oidn.api.commit_device)(device) };
        oidn.check("creating the device")?;
        Ok(oidn)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The device OIDN picked (its `type` parameter).
    pub fn device_kind(&self) -> &'static str {
        // SAFETY: a committed device and a NUL-terminated parameter name.
        let code = unsafe { (self.api.get_device_int)(self.device, c"type".as_ptr()) };
        match code {
            1 => "CPU",
            2 => "SYCL",
            3 => "CUDA",
            4 => "HIP",
            5 => "Metal",
            _ => "unknown",
        }
    }

    fn check(&self, what: &str) -> Result<()> {
        let mut message: *const c_char = std::ptr::null();
        // SAFETY: the device is valid; OIDN owns the returned string.
        let code = unsafe { (self.api.get_device_error)(self.device, &mut message) };
        if code != 0 {
            let text = if message.is_null() {
                String::new()
            } else {
                unsafe { CStr::from_ptr(message) }
                    .to_string_lossy()
                    .into_owned()
            };
            bail!("OIDN error {code} {what}: {text}");
        }
        Ok(())
    }

    /// Denoises the snapshot's mean image with its albedo and normal. Buffers
    /// and filters are kept for the next call of the same size and quality.
    pub fn denoise(&mut self, film: &FilmSnapshot, quality: Quality) -> Result<Image> {
        let (w, h) = (film.width as usize, film.height as usize);
        let fits = self
            .cache
            .as_ref()
            .is_some_and(|c| c.size == (w, h) && c.quality == quality);
        if !fits {
            self.release_cache();
            self.cache = Some(self.build_filters(w, h, quality)?);
        }
        let cache = self.cache.as_ref().expect("built above");
        for (buffer, image) in cache
            .buffers
            .iter()
            .zip([film.mean(), film.albedo(), film.normal()])
        {
            // SAFETY: the buffer holds w * h float3 and is host-accessible (OIDN's default storage).
            let dst = unsafe {
                std::slice::from_raw_parts_mut(
                    (self.api.get_buffer_data)(*buffer) as *mut [f32; 3],
                    w * h,
                )
            };
            dst.copy_from_slice(&image.pixels);
        }
        // Prefilter the auxiliary images in place, then the colour with cleanAux.
        for filter in cache.filters {
            unsafe { (self.api.execute_filter)(filter) };
        }
        self.check("running the RT filters")?;
        let out = unsafe {
            std::slice::from_raw_parts(
                (self.api.get_buffer_data)(cache.buffers[3]) as *const [f32; 3],
                w * h,
            )
        }
        .to_vec();
        Ok(Image::new(film.width, film.height, out))
    }

    /// Buffers (colour, albedo, normal, output) and the three committed filters.
    fn build_filters(&self, w: usize, h: usize, quality: Quality) -> Result<Filters> {
        let name = |s: &str| CString::new(s).expect("no NUL");
        // SAFETY: plain C calls on live handles; images match the buffers' size.
        unsafe {
            let buffers: [Handle; 4] =
                std::array::from_fn(|_| (self.api.new_buffer)(self.device, w * h * 12));
            self.check("allocating buffers")?;
            let filter = |inputs: &[(&str, Handle)], output: Handle, flags: &[(&str, bool)]| {
                let f = (self.api.new_filter)(self.device, name("RT").as_ptr());
                for (slot, buffer) in inputs.iter().chain([("output", output)].iter()) {
                    (self.api.set_filter_image)(
                        f,
                        name(slot).as_ptr(),
                        *buffer,
                        FORMAT_FLOAT3,
                        w,
                        h,
                        0,
                        0,
                        0,
                    );
                }
                for (flag, value) in flags {
                    (self.api.set_filter_bool)(f, name(flag).as_ptr(), *value);
                }
                (self.api.set_filter_int)(f, name("quality").as_ptr(), quality.code());
                (self.api.commit_filter)(f);
                f
            };
            let filters = [
                filter(&[("albedo", buffers[1])], buffers[1], &[]),
                filter(&[("normal", buffers[2])], buffers[2], &[]),
                filter(
                    &[
                        ("color", buffers[0]),
                        ("albedo", buffers[1]),
                        ("normal", buffers[2]),
                    ],
                    buffers[3],
                    &[("hdr", true), ("cleanAux", true)],
                ),
            ];
            self.check("creating the RT filters")?;
            Ok(Filters {
                size: (w, h),
                quality,
                buffers,
                filters,
            })
        }
    }

    fn release_cache(&mut self) {
        if let Some(c) = self.cache.take() {
            // SAFETY: the handles were created by this device and are released once.
            unsafe {
                for f in c.filters {
                    (self.api.release_filter)(f);
                }
                for b in c.buffers {
                    (self.api.release_buffer)(b);
                }
            }
        }
    }
}

/// OIDN objects kept between calls of one image size and quality.
struct Filters {
    size: (usize, usize),
    quality: Quality,
    buffers: [Handle; 4],
    filters: [Handle; 3],
}

impl Drop for Oidn {
    fn drop(&mut self) {
        self.release_cache();
        // SAFETY: the device was created by this library and is released once.
        unsafe { (self.api.release_device)(self.device) };
    }
}
