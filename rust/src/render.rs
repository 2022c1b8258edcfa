//! Offscreen triangle rasteriser: perspective camera, z-buffer, Lambert shading with a texture,
//! vertex colours or a flat grey. No OpenGL; rayon over horizontal bands of the image.
//!
//! ## How it stays deterministic
//! Triangles are set up in parallel (order-preserving), then binned in triangle order into bands of
//! [`BAND_ROWS`] rows. Each band owns its pixels and draws its triangles in index order with a
//! strict depth test, so a tie in depth goes to the lower triangle index. No value depends on which
//! thread drew which band, so the image is bit-identical for any thread count.
//!
//! ## Geometry
//! * The camera is a world -> camera affine map `view` (3 x 4, row-major); the camera looks along
//!   its `-z` axis with `+y` up (OpenGL convention). `fov_y` is the full vertical field of view.
//! * Pixel `(row, col)` has its centre at screen `(col + 0.5, row + 0.5)`; row 0 is the top.
//! * Triangles are clipped against the near plane and a guard band (a widened frustum), then snapped
//!   to 1/256 pixel; coverage uses exact integer edge functions with the top-left rule, so meshes
//!   are watertight (no cracks, no pixel drawn twice by two triangles sharing an edge).
//! * Attributes are interpolated perspective-correctly with the barycentrics of the original
//!   triangle. Lighting is two-sided: a normal is flipped when its triangle faces away.

use crate::error::{Error, Result};
use glam::DVec3;
use rayon::prelude::*;

/// Largest accepted image side, pixels.
pub const MAX_SIDE: usize = 16_384;
/// Largest accepted image area, pixels (64 Mi: 192 MiB of RGB).
pub const MAX_PIXELS: usize = 1 << 26;
/// Rows per band, the unit of parallel work.
pub const BAND_ROWS: usize = 16;

const SUBPIX: f64 = 256.0;
/// Triangles per parallel set-up task.
const SETUP_CHUNK: usize = 4096;
/// The guard band: triangles are clipped to a frustum this many times wider than the image.
const GUARD: f64 = 2.0;

/// A row-major RGB `u8` image view (`height x width x 3`).
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    /// `height * width * 3` bytes, row 0 on top.
    pub data: &'a [u8],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

/// The mesh to draw, as flat row-major slices (`vertices` is `V x 3`, `triangles` is `T x 3`, ...).
#[derive(Clone, Copy, Debug, Default)]
pub struct MeshView<'a> {
    /// `V x 3` positions (any unit; the camera must use the same).
    pub vertices: &'a [f32],
    /// `T x 3` vertex indices.
    pub triangles: &'a [i32],
    /// `V x 3` vertex normals; when absent each triangle is shaded with its face normal.
    pub normals: Option<&'a [f32]>,
    /// `V x 2` texture coordinates, origin at the bottom-left of `texture`.
    pub uv: Option<&'a [f32]>,
    /// `V x 3` vertex colours, used when there is no texture.
    pub colors: Option<&'a [u8]>,
    /// Colour texture, used with `uv`.
    pub texture: Option<ImageView<'a>>,
}

/// Camera, light and output settings.
#[derive(Clone, Copy, Debug)]
pub struct RenderParams {
    /// World -> camera affine map, 3 rows x 4 columns, row-major.
    pub view: [f64; 12],
    /// Full vertical field of view, radians, in (0, pi).
    pub fov_y: f64,
    /// Near clipping distance (> 0, camera units).
    pub near: f64,
    /// Output columns.
    pub width: usize,
    /// Output rows.
    pub height: usize,
    /// Direction toward the light, world space (normalised here; zero means no diffuse term).
    pub light: [f64; 3],
    /// Lambert: `albedo * (ambient + diffuse * max(0, n . l))`.
    pub ambient: f32,
    /// See `ambient`.
    pub diffuse: f32,
    /// Albedo when there is neither texture nor vertex colours.
    pub grey: u8,
    /// Colour of pixels no triangle covers.
    pub background: [u8; 3],
}

/// Output buffers: `rgb` is `height x width x 3`; `depth` (distance along the view axis, +inf for
/// background) and `triangle` (index of the visible triangle, -1 for background) are `height x width`.
pub struct Outputs<'a> {
    /// `height * width * 3` bytes.
    pub rgb: &'a mut [u8],
    /// Optional depth buffer.
    pub depth: Option<&'a mut [f32]>,
    /// Optional triangle-index buffer.
    pub triangle: Option<&'a mut [i32]>,
}

/// Check an image size before anything is allocated for it.
pub fn check_size(width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(Error::invalid(
            "size",
            format!("must be positive, got {height} x {width}"),
        ));
    }
    if width > MAX_SIDE || height > MAX_SIDE || width.saturating_mul(height) > MAX_PIXELS {
        return Err(Error::invalid(
            "size",
            format!("{height} x {width} exceeds the limit ({MAX_SIDE} per side, {MAX_PIXELS} pixels)"),
        ));
    }
    Ok(())
}

/// A clipped, projected, snapped sub-triangle of an original triangle.
struct Setup {
    tri: u32,
    /// Snapped screen positions, 1/256 pixel.
    x: [i64; 3],
    y: [i64; 3],
    /// 1 / view depth at each vertex.
    iz: [f64; 3],
    /// Barycentrics of each vertex in the original triangle.
    bary: [[f64; 3]; 3],
    /// Twice the signed area (> 0 after reordering).
    area: i64,
    /// Pixel bounding box, inclusive, clamped to the image.
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
    /// Whether the original triangle faces away from the camera (normals are flipped).
    back: bool,
}

#[derive(Clone, Copy)]
struct ClipVert {
    p: [f64; 3],
    b: [f64; 3],
}

fn validate(mesh: &MeshView, params: &RenderParams, out: &Outputs) -> Result<usize> {
    check_size(params.width, params.height)?;
    if !mesh.vertices.len().is_multiple_of(3) {
        return Err(Error::invalid("vertices", "length must be a multiple of 3 (V x 3)"));
    }
    let nv = mesh.vertices.len() / 3;
    if !mesh.triangles.len().is_multiple_of(3) {
        return Err(Error::invalid("triangles", "length must be a multiple of 3 (T x 3)"));
    }
    if mesh.triangles.len() / 3 > u32::MAX as usize {
        return Err(Error::invalid("triangles", "too many triangles"));
    }
    if let Some(bad) = mesh.triangles.iter().find(|&&i| i < 0 || i as usize >= nv) {
        return Err(Error::invalid(
            "triangles",
            format!("index {bad} out of range [0, {nv})"),
        ));
    }
    let check = |name: &'static str, len: Option<usize>, width: usize| -> Result<()> {
        match len {
            Some(l) if l != nv * width => Err(Error::invalid(
                name,
                format!("must have {nv} x {width} values, got {l}"),
            )),
            _ => Ok(()),
        }
    };
    check("normals", mesh.normals.map(|a| a.len()), 3)?;
    check("uv", mesh.uv.map(|a| a.len()), 2)?;
    check("colors", mesh.colors.map(|a| a.len()), 3)?;
    if let Some(t) = mesh.texture {
        if t.width == 0 || t.height == 0 || t.data.len() != t.width.saturating_mul(t.height).saturating_mul(3) {
            return Err(Error::invalid(
                "texture",
                "must be a non-empty height x width x 3 image",
            ));
        }
        if mesh.uv.is_none() {
            return Err(Error::invalid("uv", "a texture needs texture coordinates"));
        }
    }
    if params.view.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("view", "must be finite"));
    }
    if !(params.fov_y > 0.0 && params.fov_y < std::f64::consts::PI) {
        return Err(Error::invalid(
            "fov_y",
            format!("must be in (0, pi) radians, got {}", params.fov_y),
        ));
    }
    if !(params.near > 0.0 && params.near.is_finite()) {
        return Err(Error::invalid(
            "near",
            format!("must be positive and finite, got {}", params.near),
        ));
    }
    if params.light.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("light", "must be finite"));
    }
    if !(params.ambient.is_finite() && params.diffuse.is_finite()) {
        return Err(Error::invalid("ambient", "ambient and diffuse must be finite"));
    }
    let npx = params.width * params.height;
    if out.rgb.len() != npx * 3 {
        return Err(Error::invalid("rgb", format!("output must have {npx} x 3 bytes")));
    }
    if out.depth.as_ref().is_some_and(|d| d.len() != npx) {
        return Err(Error::invalid("depth", format!("output must have {npx} values")));
    }
    if out.triangle.as_ref().is_some_and(|d| d.len() != npx) {
        return Err(Error::invalid("triangle", format!("output must have {npx} values")));
    }
    Ok(nv)
}

/// Render `mesh` into `out`. Degenerate triangles and triangles with a non-finite vertex are
/// skipped; an empty mesh gives the background.
pub fn render(mesh: &MeshView, params: &RenderParams, out: Outputs) -> Result<()> {
    validate(mesh, params, &out)?;
    let (w, h) = (params.width, params.height);
    let focal = 0.5 * h as f64 / (0.5 * params.fov_y).tan();
    let v = &params.view;
    let to_cam = |i: usize| -> [f64; 3] {
        let p = [
            mesh.vertices[3 * i] as f64,
            mesh.vertices[3 * i + 1] as f64,
            mesh.vertices[3 * i + 2] as f64,
        ];
        let row = |r: usize| v[4 * r] * p[0] + v[4 * r + 1] * p[1] + v[4 * r + 2] * p[2] + v[4 * r + 3];
        [row(0), row(1), row(2)]
    };
    let ntri = mesh.triangles.len() / 3;
    // Set up in fixed chunks of triangles; concatenating the chunks in order keeps triangle order.
    let chunks: Vec<Vec<Setup>> = (0..ntri.div_ceil(SETUP_CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut local = Vec::with_capacity(SETUP_CHUNK);
            for t in c * SETUP_CHUNK..((c + 1) * SETUP_CHUNK).min(ntri) {
                let idx = [
                    mesh.triangles[3 * t] as usize,
                    mesh.triangles[3 * t + 1] as usize,
                    mesh.triangles[3 * t + 2] as usize,
                ];
                let cam = [to_cam(idx[0]), to_cam(idx[1]), to_cam(idx[2])];
                if cam.iter().flatten().all(|c| c.is_finite()) {
                    setup_triangle(t as u32, cam, focal, w, h, params.near, &mut local);
                }
            }
            local
        })
        .collect();
    let setups: Vec<Setup> = chunks.into_iter().flatten().collect();

    // Bin in triangle order: each band's list is sorted by triangle index.
    let nbands = h.div_ceil(BAND_ROWS);
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); nbands];
    for (k, s) in setups.iter().enumerate() {
        for bin in &mut bins[s.y0 / BAND_ROWS..=s.y1 / BAND_ROWS] {
            bin.push(k as u32);
        }
    }

    let light = normalize(DVec3::from_array(params.light));
    let shade = Shader { mesh, params, light };
    let Outputs { rgb, depth, triangle } = out;
    let band_px = BAND_ROWS * w;
    let mut depth_chunks: Vec<Option<&mut [f32]>> = match depth {
        Some(d) => d.chunks_mut(band_px).map(Some).collect(),
        None => (0..nbands).map(|_| None).collect(),
    };
    let mut tri_chunks: Vec<Option<&mut [i32]>> = match triangle {
        Some(d) => d.chunks_mut(band_px).map(Some).collect(),
        None => (0..nbands).map(|_| None).collect(),
    };
    rgb.par_chunks_mut(band_px * 3)
        .zip(depth_chunks.par_iter_mut())
        .zip(tri_chunks.par_iter_mut())
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(b, (((rgb_band, depth_band), tri_band), bin))| {
            draw_band(
                b * BAND_ROWS,
                rgb_band,
                depth_band.as_deref_mut(),
                tri_band.as_deref_mut(),
                bin,
                &setups,
                &shade,
            );
        });
    Ok(())
}

/// `a / |a|`, or zero for a zero or non-finite length. Divides (glam's `normalize` multiplies by
/// `1 / |a|`, which differs in the last bit) so that images stay bit-identical.
fn normalize(a: DVec3) -> DVec3 {
    let n = a.length();
    if n > 0.0 && n.is_finite() {
        a / n
    } else {
        DVec3::ZERO
    }
}

/// Clip a camera-space triangle to the near plane and the guard band, project, snap, and push the
/// resulting fan of sub-triangles.
fn setup_triangle(tri: u32, cam: [[f64; 3]; 3], focal: f64, w: usize, h: usize, near: f64, out: &mut Vec<Setup>) {
    // Facing, from the camera-space geometric normal and the ray to the first vertex.
    let c = cam.map(DVec3::from_array);
    let back = (c[1] - c[0]).cross(c[2] - c[0]).dot(c[0]) > 0.0;
    let mut poly = Poly::default();
    for (k, &p) in cam.iter().enumerate() {
        let mut b = [0.0; 3];
        b[k] = 1.0;
        poly.push(ClipVert { p, b });
    }
    // Planes `a x + b y + c z + d >= 0` inside, camera space (depth is -z).
    let (cx, cy) = (0.5 * w as f64, 0.5 * h as f64);
    let g = GUARD * cx.max(cy) / focal; // guard band, in tan units beyond the image edge
    let (tx, ty) = (cx / focal + g, cy / focal + g);
    let planes: [[f64; 4]; 5] = [
        [0.0, 0.0, -1.0, -near],
        [-1.0, 0.0, -tx, 0.0],
        [1.0, 0.0, -tx, 0.0],
        [0.0, -1.0, -ty, 0.0],
        [0.0, 1.0, -ty, 0.0],
    ];
    let inside_all = cam.iter().all(|p| planes.iter().all(|q| plane_eval(q, p) >= 0.0));
    if !inside_all {
        for q in planes.iter() {
            poly = clip(poly.as_slice(), q);
            if poly.len() < 3 {
                return;
            }
        }
    }
    let mut proj = [(0i64, 0i64, 0f64); MAX_POLY];
    for (pr, c) in proj.iter_mut().zip(poly.as_slice()) {
        let d = -c.p[2];
        let x = cx + focal * c.p[0] / d;
        let y = cy - focal * c.p[1] / d;
        *pr = ((x * SUBPIX).round() as i64, (y * SUBPIX).round() as i64, 1.0 / d);
    }
    let poly = poly.as_slice();
    for k in 1..poly.len() - 1 {
        let ids = [0, k, k + 1];
        let mut x = ids.map(|i| proj[i].0);
        let mut y = ids.map(|i| proj[i].1);
        let mut iz = ids.map(|i| proj[i].2);
        let mut bary = ids.map(|i| poly[i].b);
        // Screen y grows downward, so a counter-clockwise triangle on screen has negative area here.
        let mut area = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0]);
        if area == 0 {
            continue;
        }
        if area < 0 {
            x.swap(1, 2);
            y.swap(1, 2);
            iz.swap(1, 2);
            bary.swap(1, 2);
            area = -area;
        }
        let px = |v: i64| -> i64 { v.div_euclid(SUBPIX as i64) };
        let minx = px(*x.iter().min().unwrap_or(&0)).max(0);
        let maxx = px(*x.iter().max().unwrap_or(&0)).min(w as i64 - 1);
        let miny = px(*y.iter().min().unwrap_or(&0)).max(0);
        let maxy = px(*y.iter().max().unwrap_or(&0)).min(h as i64 - 1);
        if minx > maxx || miny > maxy {
            continue;
        }
        out.push(Setup {
            tri,
            x,
            y,
            iz,
            bary,
            area,
            x0: minx as usize,
            x1: maxx as usize,
            y0: miny as usize,
            y1: maxy as usize,
            back,
        });
    }
}

fn plane_eval(q: &[f64; 4], p: &[f64; 3]) -> f64 {
    q[0] * p[0] + q[1] * p[1] + q[2] * p[2] + q[3]
}

/// Sutherland-Hodgman against one plane `q . (p, 1) >= 0`.
fn clip(poly: &[ClipVert], q: &[f64; 4]) -> Poly {
    let f = |p: &[f64; 3]| plane_eval(q, p);
    let mut out = Poly::default();
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (fa, fb) = (f(&a.p), f(&b.p));
        if fa >= 0.0 {
            out.push(a);
        }
        if (fa >= 0.0) != (fb >= 0.0) {
            let t = fa / (fa - fb);
            let lerp = |u: [f64; 3], v: [f64; 3]| {
                [
                    u[0] + t * (v[0] - u[0]),
                    u[1] + t * (v[1] - u[1]),
                    u[2] + t * (v[2] - u[2]),
                ]
            };
            out.push(ClipVert {
                p: lerp(a.p, b.p),
                b: lerp(a.b, b.b),
            });
        }
    }
    out
}

/// Most vertices a triangle clipped by the five planes can have (3 + one per plane), plus one.
const MAX_POLY: usize = 9;

/// A clipped polygon on the stack (no allocation per triangle).
#[derive(Clone, Copy)]
struct Poly {
    v: [ClipVert; MAX_POLY],
    len: usize,
}

impl Default for Poly {
    fn default() -> Self {
        Poly {
            v: [ClipVert {
                p: [0.0; 3],
                b: [0.0; 3],
            }; MAX_POLY],
            len: 0,
        }
    }
}

impl Poly {
    fn push(&mut self, c: ClipVert) {
        // Convex clipping adds at most one vertex per plane, so this never drops one.
        if self.len < MAX_POLY {
            self.v[self.len] = c;
            self.len += 1;
        }
    }

    fn as_slice(&self) -> &[ClipVert] {
        &self.v[..self.len]
    }

    fn len(&self) -> usize {
        self.len
    }
}

/// Top-left rule as a bias on the edge function: a pixel centre exactly on an edge belongs to the
/// triangle only when that edge is a left edge (interior toward +x: `dy < 0` with y down and
/// positive area) or a top edge (horizontal, interior below: `dx > 0`).
fn edge_bias(ax: i64, ay: i64, bx: i64, by: i64) -> i64 {
    let dy = by - ay;
    let dx = bx - ax;
    let owned = dy < 0 || (dy == 0 && dx > 0);
    if owned {
        0
    } else {
        -1
    }
}

struct Shader<'a> {
    mesh: &'a MeshView<'a>,
    params: &'a RenderParams,
    light: DVec3,
}

impl Shader<'_> {
    /// Colour of the original triangle `tri` at barycentrics `b`.
    fn shade(&self, tri: usize, b: [f64; 3], back: bool) -> [u8; 3] {
        let m = self.mesh;
        let idx = [
            m.triangles[3 * tri] as usize,
            m.triangles[3 * tri + 1] as usize,
            m.triangles[3 * tri + 2] as usize,
        ];
        let vert = |i: usize| {
            DVec3::new(
                m.vertices[3 * i] as f64,
                m.vertices[3 * i + 1] as f64,
                m.vertices[3 * i + 2] as f64,
            )
        };
        let mut face = normalize((vert(idx[1]) - vert(idx[0])).cross(vert(idx[2]) - vert(idx[0])));
        // Two-sided lighting: turn the face normal toward the camera (facing was decided in camera
        // space from the same winding), then the shading normal to the same side as the face
        // normal, so inconsistent windings and inward vertex normals both shade as seen.
        if back {
            face = -face;
        }
        let n = match m.normals {
            Some(ns) => {
                let mut acc = DVec3::ZERO;
                for (k, &i) in idx.iter().enumerate() {
                    acc += b[k] * DVec3::new(ns[3 * i] as f64, ns[3 * i + 1] as f64, ns[3 * i + 2] as f64);
                }
                let a = normalize(acc);
                if a == DVec3::ZERO {
                    face
                } else if a.dot(face) < 0.0 {
                    -a
                } else {
                    a
                }
            }
            None => face,
        };
        let p = self.params;
        let lambert = n.dot(self.light).max(0.0) as f32;
        let intensity = p.ambient + p.diffuse * lambert;
        let albedo = self.albedo(&idx, b);
        albedo.map(|a| (a * intensity).round().clamp(0.0, 255.0) as u8)
    }

    fn albedo(&self, idx: &[usize; 3], b: [f64; 3]) -> [f32; 3] {
        let m = self.mesh;
        if let (Some(tex), Some(uv)) = (m.texture, m.uv) {
            let mut u = 0.0;
            let mut v = 0.0;
            for (k, &i) in idx.iter().enumerate() {
                u += b[k] * uv[2 * i] as f64;
                v += b[k] * uv[2 * i + 1] as f64;
            }
            let rgb = crate::texture::sample_rgb(tex.data, tex.width, tex.height, u, v, crate::texture::Edge::Clamp);
            return rgb.map(|x| x as f32);
        }
        if let Some(cols) = m.colors {
            let mut acc = [0.0f32; 3];
            for (k, &i) in idx.iter().enumerate() {
                for c in 0..3 {
                    acc[c] += b[k] as f32 * cols[3 * i + c] as f32;
                }
            }
            return acc;
        }
        [self.params.grey as f32; 3]
    }
}

fn draw_band(
    row0: usize,
    rgb: &mut [u8],
    mut depth_out: Option<&mut [f32]>,
    mut tri_out: Option<&mut [i32]>,
    bin: &[u32],
    setups: &[Setup],
    shade: &Shader,
) {
    let w = shade.params.width;
    let rows = rgb.len() / (3 * w);
    let row1 = row0 + rows; // exclusive
    let mut zbuf = vec![f64::INFINITY; rows * w];
    // Winner per pixel: (setup index, barycentrics of the original triangle).
    let mut win: Vec<u32> = vec![u32::MAX; rows * w];
    let mut wbary: Vec<[f64; 3]> = vec![[0.0; 3]; rows * w];
    for &k in bin {
        let s = &setups[k as usize];
        let (ya, yb) = (s.y0.max(row0), s.y1.min(row1 - 1));
        let bias = [
            edge_bias(s.x[1], s.y[1], s.x[2], s.y[2]),
            edge_bias(s.x[2], s.y[2], s.x[0], s.y[0]),
            edge_bias(s.x[0], s.y[0], s.x[1], s.y[1]),
        ];
        let inv_area = 1.0 / s.area as f64;
        for py in ya..=yb {
            let sy = py as i64 * SUBPIX as i64 + SUBPIX as i64 / 2;
            for px in s.x0..=s.x1 {
                let sx = px as i64 * SUBPIX as i64 + SUBPIX as i64 / 2;
                // Edge function of the edge opposite vertex i, positive inside.
                let e = |a: usize, b: usize| (s.x[b] - s.x[a]) * (sy - s.y[a]) - (s.y[b] - s.y[a]) * (sx - s.x[a]);
                let w0 = e(1, 2);
                let w1 = e(2, 0);
                let w2 = e(0, 1);
                if w0 + bias[0] < 0 || w1 + bias[1] < 0 || w2 + bias[2] < 0 {
                    continue;
                }
                let l = [w0 as f64 * inv_area, w1 as f64 * inv_area, w2 as f64 * inv_area];
                let iz = l[0] * s.iz[0] + l[1] * s.iz[1] + l[2] * s.iz[2];
                if iz.is_nan() || iz <= 0.0 {
                    continue;
                }
                let d = 1.0 / iz;
                let o = (py - row0) * w + px;
                if d < zbuf[o] {
                    zbuf[o] = d;
                    win[o] = k;
                    let p = [l[0] * s.iz[0] * d, l[1] * s.iz[1] * d, l[2] * s.iz[2] * d];
                    let mut b = [0.0; 3];
                    for (j, bj) in b.iter_mut().enumerate() {
                        *bj = p[0] * s.bary[0][j] + p[1] * s.bary[1][j] + p[2] * s.bary[2][j];
                    }
                    wbary[o] = b;
                }
            }
        }
    }
    // Shade once per pixel (deferred), after visibility is settled.
    let bg = shade.params.background;
    for o in 0..rows * w {
        let k = win[o];
        let (col, tri) = if k == u32::MAX {
            (bg, -1)
        } else {
            let s = &setups[k as usize];
            (shade.shade(s.tri as usize, wbary[o], s.back), s.tri as i32)
        };
        rgb[3 * o..3 * o + 3].copy_from_slice(&col);
        if let Some(d) = depth_out.as_deref_mut() {
            d[o] = zbuf[o] as f32;
        }
        if let Some(t) = tri_out.as_deref_mut() {
            t[o] = tri;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(w: usize, h: usize) -> RenderParams {
        // Camera at z = 5 looking at the origin.
        RenderParams {
            view: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, -5.0],
            fov_y: 0.8,
            near: 0.01,
            width: w,
            height: h,
            light: [0.0, 0.0, 1.0],
            ambient: 0.2,
            diffuse: 0.8,
            grey: 200,
            background: [1, 2, 3],
        }
    }

    fn run(mesh: &MeshView, p: &RenderParams) -> (Vec<u8>, Vec<i32>) {
        let mut rgb = vec![0u8; p.width * p.height * 3];
        let mut tri = vec![0i32; p.width * p.height];
        render(
            mesh,
            p,
            Outputs {
                rgb: &mut rgb,
                depth: None,
                triangle: Some(&mut tri),
            },
        )
        .unwrap();
        (rgb, tri)
    }

    #[test]
    fn empty_mesh_is_background() {
        let p = params(7, 5);
        let (rgb, tri) = run(&MeshView::default(), &p);
        assert!(rgb.chunks(3).all(|c| c == [1, 2, 3]));
        assert!(tri.iter().all(|&t| t == -1));
    }

    #[test]
    fn quad_split_is_watertight() {
        // Two triangles sharing a diagonal cover each pixel of the square exactly once.
        let v = [-1.0f32, -1.0, 0.0, 1.0, -1.0, 0.0, 1.0, 1.0, 0.0, -1.0, 1.0, 0.0];
        let t = [0, 1, 2, 0, 2, 3];
        let p = params(64, 64);
        let (_, tri) = run(
            &MeshView {
                vertices: &v,
                triangles: &t,
                ..Default::default()
            },
            &p,
        );
        let covered = tri.iter().filter(|&&t| t >= 0).count();
        // Side on screen: 2 * focal / 5, focal = 32 / tan(0.4).
        let side = 2.0 * (32.0 / 0.4f64.tan()) / 5.0;
        assert!(
            (covered as f64 - side * side).abs() < 4.0 * side,
            "{covered} vs {}",
            side * side
        );
    }

    #[test]
    fn nan_and_degenerate_are_skipped_and_bad_indices_rejected() {
        let v = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, f32::NAN, 1.0, 0.0, 2.0, 0.0, 0.0];
        let p = params(16, 16);
        let (_, tri) = run(
            &MeshView {
                vertices: &v,
                triangles: &[0, 1, 2, 0, 1, 3],
                ..Default::default()
            },
            &p,
        );
        assert!(tri.iter().all(|&t| t == -1));
        let mut rgb = vec![0u8; 16 * 16 * 3];
        let e = render(
            &MeshView {
                vertices: &v,
                triangles: &[0, 1, 4],
                ..Default::default()
            },
            &p,
            Outputs {
                rgb: &mut rgb,
                depth: None,
                triangle: None,
            },
        );
        assert!(matches!(e, Err(Error::InvalidArgument { arg: "triangles", .. })));
    }

    #[test]
    fn triangle_through_camera_plane_is_clipped() {
        // A floor triangle reaching behind the camera must not panic and must fill the lower half.
        let v = [-1000.0f32, -1.0, -100.0, 1000.0, -1.0, -100.0, 0.0, -1.0, 1000.0];
        let p = params(32, 32);
        let (_, tri) = run(
            &MeshView {
                vertices: &v,
                triangles: &[0, 1, 2],
                ..Default::default()
            },
            &p,
        );
        assert!(tri[16 * 32..].iter().all(|&t| t == 0));
        assert!(tri[..15 * 32].iter().all(|&t| t == -1));
    }

    #[test]
    fn one_and_four_threads_are_bit_identical() {
        // A fan of overlapping, differently coloured triangles at varied depths.
        let mut v = Vec::new();
        let mut c = Vec::new();
        let mut t = Vec::new();
        for k in 0..200 {
            let a = k as f32 * 0.1;
            let z = (k % 7) as f32 * 0.05 - 0.2;
            v.extend_from_slice(&[
                0.0,
                0.0,
                z,
                2.0 * a.cos(),
                2.0 * a.sin(),
                z + 0.3,
                2.0 * (a + 0.5).cos(),
                2.0 * (a + 0.5).sin(),
                z - 0.3,
            ]);
            c.extend_from_slice(&[(k * 37 % 256) as u8, (k * 91 % 256) as u8, (k * 13 % 256) as u8].repeat(3));
            t.extend_from_slice(&[3 * k, 3 * k + 1, 3 * k + 2]);
        }
        let mesh = MeshView {
            vertices: &v,
            triangles: &t,
            colors: Some(&c),
            ..Default::default()
        };
        let p = params(97, 83);
        let run_in = |n: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| {
                let mut rgb = vec![0u8; 97 * 83 * 3];
                let mut depth = vec![0f32; 97 * 83];
                render(
                    &mesh,
                    &p,
                    Outputs {
                        rgb: &mut rgb,
                        depth: Some(&mut depth),
                        triangle: None,
                    },
                )
                .unwrap();
                (rgb, depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>())
            })
        };
        assert_eq!(run_in(1), run_in(4));
    }

    #[test]
    fn size_limits() {
        assert!(check_size(0, 10).is_err());
        assert!(check_size(MAX_SIDE + 1, 1).is_err());
        assert!(check_size(MAX_SIDE, MAX_SIDE).is_err());
        assert!(check_size(512, 512).is_ok());
    }
}
