//! The wgpu backend: the whole frame as WGSL compute shaders (`shaders/`). Forward:
//! projection (one invocation per Gaussian, counting the tiles each splat touches), an
//! exclusive prefix sum of the per-tile counts, a scatter of (depth, index) pairs into
//! the tile lists, a per-tile sort by (depth, index) and the front-to-back blend (one
//! workgroup per 16x16 tile). Backward: the reverse blend, then the chain from per-splat
//! 2D gradients to the parameters (one invocation per Gaussian). Both mirror the CPU
//! code step by step; the forward pass reads back what the CPU backward needs.

use super::project::{Splat, View};
use super::raster::{State, TILE};
use super::{check_backward, Grads, LogScales, Params, RenderError, RenderOutput};
use crate::scene::Camera;
use wgpu::util::DeviceExt;

/// A splat as the shaders read it (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuSplat {
    /// x, y, conic a, conic b, conic c, opacity, r, g, b, depth, 0, 0.
    f: [f32; 12],
    /// Pixel box `[x0, y0, x1, y1)`.
    rect: [u32; 4],
}

/// Per-frame constants of the blend shaders.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Frame {
    width: u32,
    height: u32,
    tiles_x: u32,
    pad: u32,
    bg: [f32; 4],
}

/// The camera and scene sizes of the projection shaders (`View` in project_common.wgsl).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuView {
    /// World-to-camera rows, translation in the fourth column.
    w: [[f32; 4]; 3],
    campos: [f32; 4],
    /// fx, fy, cx, cy.
    focal: [f32; 4],
    lim: [f32; 4],
    /// width, height, tiles_x, tiles_y.
    dims: [u32; 4],
    /// Gaussians, SH triples per Gaussian, 1 when anisotropic, workgroups per grid row.
    counts: [u32; 4],
}

/// The iteration space of the binning shaders (`Grid` in splat.wgsl).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Grid {
    n: u32,
    tiles_x: u32,
    ntiles: u32,
    groups_x: u32,
}

/// A wgpu device with the renderer's pipelines.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    project: wgpu::ComputePipeline,
    project_back: wgpu::ComputePipeline,
    scan: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
    sort: wgpu::ComputePipeline,
    forward: wgpu::ComputePipeline,
    backward: wgpu::ComputePipeline,
    max_binding: u64,
    /// Adapter name and backend, for reports.
    pub adapter: String,
}

fn gpu_err(what: &str, e: impl std::fmt::Display) -> RenderError {
    RenderError::Invalid(format!("wgpu: {what}: {e}"))
}

const SPLAT: &str = include_str!("../../shaders/splat.wgsl");
const BLEND_COMMON: &str = include_str!("../../shaders/blend_common.wgsl");
const PROJECT_COMMON: &str = include_str!("../../shaders/project_common.wgsl");

/// Workgroups per dimension at most (WebGPU's limit).
const MAX_GROUPS: u32 = 65535;

/// A 2D grid of at least `groups` workgroups, at most [`MAX_GROUPS`] wide.
fn grid2(groups: u32) -> (u32, u32) {
    let x = groups.min(MAX_GROUPS);
    (x, if x == 0 { 0 } else { groups.div_ceil(x) })
}

fn to_u32(what: &str, v: usize) -> Result<u32, RenderError> {
    u32::try_from(v).map_err(|_| RenderError::Invalid(format!("wgpu: {v} {what} exceed u32")))
}

fn pack(splats: &[Splat<f32>]) -> Vec<GpuSplat> {
    splats
        .iter()
        .map(|s| GpuSplat {
            f: [
                s.xy[0], s.xy[1], s.conic[0], s.conic[1], s.conic[2], s.opacity, s.color[0],
                s.color[1], s.color[2], s.depth, 0.0, 0.0,
            ],
            rect: s.rect,
        })
        .collect()
}

fn unpack(s: &GpuSplat) -> Splat<f32> {
    let f = &s.f;
    Splat {
        xy: [f[0], f[1]],
        conic: [f[2], f[3], f[4]],
        opacity: f[5],
        color: [f[6], f[7], f[8]],
        depth: f[9],
        rect: s.rect,
    }
}

/// Copies `n` elements of type `T` out of read-back bytes (buffers are padded, and
/// mapped bytes need not be aligned for `T`).
fn take<T: bytemuck::Pod>(bytes: &[u8], n: usize) -> Vec<T> {
    let sz = std::mem::size_of::<T>();
    bytes[..n * sz]
        .chunks_exact(sz)
        .map(bytemuck::pod_read_unaligned)
        .collect()
}

impl Gpu {
    /// Opens the first adapter wgpu finds (Vulkan, e.g. Mesa lavapipe on a CPU-only
    /// machine); `Ok(None)` when there is none.
    pub fn new() -> Result<Option<Gpu>, RenderError> {
        Self::open(true)
    }

    /// [`Gpu::new`]; with `subgroups` false the backward sums per-splat gradients in
    /// workgroup memory even where the adapter has subgroups (the path of adapters
    /// without them, so that tests and benchmarks can run it).
    pub fn open(subgroups: bool) -> Result<Option<Gpu>, RenderError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let Ok(adapter) =
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            }))
        else {
            return Ok(None);
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        // Subgroup sums make the backward's per-splat reduction barrier-free.
        let subgroups = subgroups && adapter.features().contains(wgpu::Features::SUBGROUP);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("riggs render"),
            required_features: if subgroups {
                wgpu::Features::SUBGROUP
            } else {
                wgpu::Features::empty()
            },
            required_limits: wgpu::Limits {
                max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
                max_buffer_size: limits.max_buffer_size,
                // The projection backward binds 11 storage buffers.
                max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
                ..wgpu::Limits::default()
            },
            ..Default::default()
        }))
        .map_err(|e| gpu_err("request_device", e))?;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = |name: &str, parts: &[&str]| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(parts.concat().into()),
            });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let reduce = if subgroups {
            include_str!("../../shaders/blend_reduce_subgroup.wgsl")
        } else {
            include_str!("../../shaders/blend_reduce_workgroup.wgsl")
        };
        let gpu = Gpu {
            project: pipeline(
                "project_forward",
                &[
                    SPLAT,
                    PROJECT_COMMON,
                    include_str!("../../shaders/project_forward.wgsl"),
                ],
            ),
            project_back: pipeline(
                "project_backward",
                &[
                    SPLAT,
                    PROJECT_COMMON,
                    include_str!("../../shaders/project_backward.wgsl"),
                ],
            ),
            scan: pipeline(
                "bin_scan",
                &[SPLAT, include_str!("../../shaders/bin_scan.wgsl")],
            ),
            scatter: pipeline(
                "bin_scatter",
                &[SPLAT, include_str!("../../shaders/bin_scatter.wgsl")],
            ),
            sort: pipeline(
                "bin_sort",
                &[SPLAT, include_str!("../../shaders/bin_sort.wgsl")],
            ),
            forward: pipeline(
                "blend_forward",
                &[
                    SPLAT,
                    BLEND_COMMON,
                    include_str!("../../shaders/blend_forward.wgsl"),
                ],
            ),
            backward: pipeline(
                "blend_backward",
                &[
                    SPLAT,
                    BLEND_COMMON,
                    reduce,
                    include_str!("../../shaders/blend_backward.wgsl"),
                ],
            ),
            max_binding: limits
                .max_storage_buffer_binding_size
                .min(limits.max_buffer_size),
            adapter: format!("{} ({:?})", info.name, info.backend),
            device,
            queue,
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err("shader pipelines", e));
        }
        Ok(Some(gpu))
    }

    fn check_size(&self, name: &str, bytes: usize) -> Result<(), RenderError> {
        if bytes as u64 > self.max_binding {
            return Err(RenderError::Invalid(format!(
                "wgpu: {name} needs {} MiB, the adapter binds at most {} MiB",
                bytes >> 20,
                self.max_binding >> 20
            )));
        }
        Ok(())
    }

    /// A storage buffer holding `data` (at least one 64-byte splat: bindings may not be
    /// smaller than one element).
    fn storage(
        &self,
        name: &str,
        data: &[u8],
        extra: wgpu::BufferUsages,
    ) -> Result<wgpu::Buffer, RenderError> {
        self.check_size(name, data.len())?;
        let mut small = [0u8; 64];
        let contents = if data.len() < 64 {
            small[..data.len()].copy_from_slice(data);
            &small[..]
        } else {
            data
        };
        Ok(self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(name),
                contents,
                usage: wgpu::BufferUsages::STORAGE | extra,
            }))
    }

    /// A zero-filled storage buffer of `bytes` (at least 64, as for [`Gpu::storage`]).
    fn zeroed(
        &self,
        name: &str,
        bytes: usize,
        extra: wgpu::BufferUsages,
    ) -> Result<wgpu::Buffer, RenderError> {
        self.check_size(name, bytes)?;
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(name),
            size: bytes.max(64) as u64,
            usage: wgpu::BufferUsages::STORAGE | extra,
            mapped_at_creation: false,
        }))
    }

    fn uniform<T: bytemuck::Pod>(&self, v: &T) -> wgpu::Buffer {
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("constants"),
                contents: bytemuck::bytes_of(v),
                usage: wgpu::BufferUsages::UNIFORM,
            })
    }

    /// The parameters as the projection shaders bind them (bindings 1-5).
    fn param_buffers(&self, p: &Params<f32>) -> Result<Vec<wgpu::Buffer>, RenderError> {
        let none = wgpu::BufferUsages::empty();
        let scales: &[u8] = match &p.log_scales {
            LogScales::Isotropic(s) => bytemuck::cast_slice(s),
            LogScales::Anisotropic(s) => bytemuck::cast_slice(s),
        };
        Ok(vec![
            self.storage("means", bytemuck::cast_slice(&p.means), none)?,
            self.storage("log scales", scales, none)?,
            self.storage("rotations", bytemuck::cast_slice(&p.rotations), none)?,
            self.storage(
                "opacity logits",
                bytemuck::cast_slice(&p.opacity_logits),
                none,
            )?,
            self.storage("SH", bytemuck::cast_slice(&p.sh), none)?,
        ])
    }

    /// The projection shaders' constants for `p` seen through `v`.
    fn view_uniform(
        &self,
        v: &View<f32>,
        p: &Params<f32>,
        groups_x: u32,
    ) -> Result<wgpu::Buffer, RenderError> {
        let row = |r: usize| [v.w[r][0], v.w[r][1], v.w[r][2], v.t[r]];
        let gv = GpuView {
            w: [row(0), row(1), row(2)],
            campos: [v.campos[0], v.campos[1], v.campos[2], 0.0],
            focal: [v.fx, v.fy, v.cx, v.cy],
            lim: [v.lim[0], v.lim[1], 0.0, 0.0],
            dims: [
                v.width,
                v.height,
                v.width.div_ceil(TILE),
                v.height.div_ceil(TILE),
            ],
            counts: [
                to_u32("Gaussians", p.len())?,
                to_u32("SH triples", p.coeffs())?,
                matches!(p.log_scales, LogScales::Anisotropic(_)) as u32,
                groups_x,
            ],
        };
        Ok(self.uniform(&gv))
    }

    /// Records `pipeline` over `groups` workgroups with `buffers` bound in order.
    fn pass(
        &self,
        enc: &mut wgpu::CommandEncoder,
        pipeline: &wgpu::ComputePipeline,
        buffers: &[&wgpu::Buffer],
        groups: (u32, u32),
    ) {
        if groups.0 == 0 || groups.1 == 0 {
            return;
        }
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let bind = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, 1);
    }

    /// Submits `enc` and copies `read` back (one vector of bytes per buffer).
    fn finish(
        &self,
        mut enc: wgpu::CommandEncoder,
        read: &[&wgpu::Buffer],
    ) -> Result<Vec<Vec<u8>>, RenderError> {
        let staging: Vec<wgpu::Buffer> = read
            .iter()
            .map(|b| {
                let s = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("readback"),
                    size: b.size(),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(b, 0, &s, 0, b.size());
                s
            })
            .collect();
        self.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        for (i, s) in staging.iter().enumerate() {
            let tx = tx.clone();
            s.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = tx.send((i, r));
            });
        }
        drop(tx);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| gpu_err("poll", e))?;
        for (_, r) in rx.iter() {
            r.map_err(|e| gpu_err("map", e))?;
        }
        staging
            .iter()
            .map(|s| {
                let v = s
                    .get_mapped_range(..)
                    .map_err(|e| gpu_err("mapped range", e))?
                    .to_vec();
                s.unmap();
                Ok(v)
            })
            .collect()
    }

    fn encoder(&self) -> wgpu::CommandEncoder {
        self.device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
    }

    /// [`super::forward`] on the GPU (f32): projection, binning and blend.
    pub fn forward(
        &self,
        params: &Params<f32>,
        camera: &Camera,
        background: [f32; 3],
    ) -> Result<RenderOutput<f32>, RenderError> {
        params.validate()?;
        let view = View::<f32>::new(camera);
        let n = params.len();
        let (w, h) = (view.width, view.height);
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let ntiles = tiles_x as usize * tiles_y as usize;
        let npix = w as usize * h as usize;
        let n32 = to_u32("Gaussians", n)?;
        let ntiles32 = to_u32("tiles", ntiles)?;
        let none = wgpu::BufferUsages::empty();
        let src = wgpu::BufferUsages::COPY_SRC;

        // Projection and per-tile counts, then their prefix sum (read back: it sizes
        // the tile lists).
        let per_gaussian = grid2(n32.div_ceil(64));
        let vu = self.view_uniform(&view, params, per_gaussian.0)?;
        let pb = self.param_buffers(params)?;
        let b_splats = self.zeroed("splats", n * 64, src)?;
        let b_counts = self.zeroed("tile counts", ntiles * 4, none)?;
        let b_start = self.zeroed("tile starts", (ntiles + 1) * 4, src)?;
        let mut enc = self.encoder();
        self.pass(
            &mut enc,
            &self.project,
            &[
                &vu, &pb[0], &pb[1], &pb[2], &pb[3], &pb[4], &b_splats, &b_counts,
            ],
            per_gaussian,
        );
        let scan_grid = self.uniform(&Grid {
            n: n32,
            tiles_x,
            ntiles: ntiles32,
            groups_x: 1,
        });
        let one = if ntiles > 0 { (1, 1) } else { (0, 0) };
        self.pass(
            &mut enc,
            &self.scan,
            &[&scan_grid, &b_counts, &b_start],
            one,
        );
        let got = self.finish(enc, &[&b_start])?;
        let tile_start: Vec<u32> = take(&got[0], ntiles + 1);
        let total = tile_start[ntiles];
        if total == u32::MAX {
            return Err(RenderError::Invalid(
                "wgpu: the tile lists overflow u32".into(),
            ));
        }
        let total = total as usize;

        // Tile lists: scatter, per-tile depth sort, then the blend.
        let b_entries = self.zeroed("tile entries", total * 4, src)?;
        let b_keys = self.zeroed("depth keys", total * 4, none)?;
        let b_cursor = self.zeroed("tile cursors", ntiles * 4, none)?;
        let mut enc = self.encoder();
        let scatter_grid = self.uniform(&Grid {
            n: n32,
            tiles_x,
            ntiles: ntiles32,
            groups_x: per_gaussian.0,
        });
        self.pass(
            &mut enc,
            &self.scatter,
            &[
                &scatter_grid,
                &b_splats,
                &b_start,
                &b_cursor,
                &b_entries,
                &b_keys,
            ],
            per_gaussian,
        );
        let per_tile = grid2(ntiles32);
        let sort_grid = self.uniform(&Grid {
            n: n32,
            tiles_x,
            ntiles: ntiles32,
            groups_x: per_tile.0,
        });
        self.pass(
            &mut enc,
            &self.sort,
            &[&sort_grid, &b_start, &b_entries, &b_keys],
            per_tile,
        );
        let frame = self.uniform(&Frame {
            width: w,
            height: h,
            tiles_x,
            pad: 0,
            bg: [background[0], background[1], background[2], 0.0],
        });
        let b_rgba = self.zeroed("rgba", npix * 16, src)?;
        let b_state = self.zeroed("state", npix * 16, src)?;
        self.pass(
            &mut enc,
            &self.forward,
            &[&frame, &b_splats, &b_start, &b_entries, &b_rgba, &b_state],
            (tiles_x, tiles_y),
        );
        let got = self.finish(enc, &[&b_splats, &b_entries, &b_rgba, &b_state])?;
        let splats: Vec<GpuSplat> = take(&got[0], n);
        let entries: Vec<u32> = take(&got[1], total);
        let rgba: Vec<[f32; 4]> = take(&got[2], npix);
        let state: Vec<[f32; 4]> = take(&got[3], npix);
        Ok(RenderOutput {
            width: w,
            height: h,
            rgb: rgba.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            alpha: rgba.iter().map(|p| p[3]).collect(),
            depth: state.iter().map(|p| p[0]).collect(),
            background,
            state: State {
                splats: splats.iter().map(unpack).collect(),
                tiles_x,
                tiles_y,
                tile_start,
                entries,
                final_t: state.iter().map(|p| p[1]).collect(),
                n_contrib: state.iter().map(|p| p[2].to_bits()).collect(),
                blend_evals: 0,
            },
        })
    }

    /// [`super::backward`] on the GPU (f32): the reverse blend and the projection's
    /// backward; `out` may come from either backend.
    pub fn backward(
        &self,
        params: &Params<f32>,
        camera: &Camera,
        out: &RenderOutput<f32>,
        d_rgb: &[[f32; 3]],
        d_alpha: &[f32],
    ) -> Result<Grads<f32>, RenderError> {
        check_backward(params, camera, out, d_rgb, d_alpha)?;
        let view = View::<f32>::new(camera);
        let st = &out.state;
        let n = st.splats.len();
        let nc = params.coeffs();
        let frame = self.uniform(&Frame {
            width: out.width,
            height: out.height,
            tiles_x: st.tiles_x,
            pad: 0,
            bg: [out.background[0], out.background[1], out.background[2], 0.0],
        });
        let none = wgpu::BufferUsages::empty();
        let src = wgpu::BufferUsages::COPY_SRC;
        let pix: Vec<[f32; 2]> = st
            .final_t
            .iter()
            .zip(&st.n_contrib)
            .map(|(&t, &c)| [t, f32::from_bits(c)])
            .collect();
        let dpix: Vec<[f32; 4]> = d_rgb
            .iter()
            .zip(d_alpha)
            .map(|(c, &a)| [c[0], c[1], c[2], a])
            .collect();
        let b_splats = self.storage("splats", bytemuck::cast_slice(&pack(&st.splats)), none)?;
        let b_start = self.storage("tile_start", bytemuck::cast_slice(&st.tile_start), none)?;
        let b_entries = self.storage("entries", bytemuck::cast_slice(&st.entries), none)?;
        let b_pix = self.storage("pixel state", bytemuck::cast_slice(&pix), none)?;
        let b_dpix = self.storage("pixel gradients", bytemuck::cast_slice(&dpix), none)?;
        let b_d2 = self.zeroed("splat gradients", n * 9 * 4, none)?;
        let mut enc = self.encoder();
        self.pass(
            &mut enc,
            &self.backward,
            &[
                &frame, &b_splats, &b_start, &b_entries, &b_pix, &b_dpix, &b_d2,
            ],
            (st.tiles_x, st.tiles_y),
        );
        let per_gaussian = grid2(to_u32("Gaussians", n)?.div_ceil(64));
        let vu = self.view_uniform(&view, params, per_gaussian.0)?;
        let pb = self.param_buffers(params)?;
        let aniso = matches!(params.log_scales, LogScales::Anisotropic(_));
        let per_scale = if aniso { 3 } else { 1 };
        let g_means = self.zeroed("mean gradients", n * 12, src)?;
        let g_scales = self.zeroed("scale gradients", n * per_scale * 4, src)?;
        let g_rot = self.zeroed("rotation gradients", n * 16, src)?;
        let g_logits = self.zeroed("opacity gradients", n * 4, src)?;
        let g_sh = self.zeroed("SH gradients", n * nc * 12, src)?;
        self.pass(
            &mut enc,
            &self.project_back,
            &[
                &vu, &pb[0], &pb[1], &pb[2], &pb[3], &pb[4], &b_d2, &g_means, &g_scales, &g_rot,
                &g_logits, &g_sh,
            ],
            per_gaussian,
        );
        let got = self.finish(enc, &[&g_means, &g_scales, &g_rot, &g_logits, &g_sh])?;
        Ok(Grads {
            means: take(&got[0], n),
            log_scales: if aniso {
                LogScales::Anisotropic(take(&got[1], n))
            } else {
                LogScales::Isotropic(take(&got[1], n))
            },
            rotations: take(&got[2], n),
            opacity_logits: take(&got[3], n),
            sh_degree: params.sh_degree,
            sh: take(&got[4], n * nc),
        })
    }
}
