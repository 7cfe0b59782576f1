//! preview: headless pictures of a case that a person can judge at a
//! glance — a small software rasteriser (orthographic camera, z-buffer,
//! flat Lambert shading) with a 3×5 pixel font for titles, legends and
//! colour-bar labels.
//!
//! The camera looks along the mesh's least principal axis (a U- or C-loop
//! is seen in its plane), with the longest axis across the image. A
//! "cutaway" panel drops the boundary faces on the camera's side of the
//! mid-plane, so the lumen and what lies in the wall show.

use crate::bundle::CaseMesh;
use nalgebra::{Matrix3, Point3, Vector3};

pub type Rgb = [u8; 3];

const BACKGROUND: Rgb = [255, 255, 255];
const INK: Rgb = [20, 20, 20];

#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<Rgb>,
}

impl Image {
    pub fn new(width: usize, height: usize) -> Image {
        Image {
            width,
            height,
            pixels: vec![BACKGROUND; width * height],
        }
    }

    fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            self.pixels[y as usize * self.width + x as usize] = c;
        }
    }

    fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for j in y..y + h {
            for i in x..x + w {
                self.put(i, j, c);
            }
        }
    }

    /// Text in the 3×5 font, `scale` pixels per font pixel; returns the
    /// x after the last glyph.
    fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Rgb) -> i64 {
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch.to_ascii_uppercase());
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        self.rect(cx + col * scale, y + row as i64 * scale, scale, scale, c);
                    }
                }
            }
            cx += 4 * scale;
        }
        cx
    }

    /// Stack images vertically.
    /// Images one above the other.
    pub fn stack(parts: Vec<Image>) -> Image {
        let width = parts.iter().map(|p| p.width).max().unwrap_or(1);
        let height = parts.iter().map(|p| p.height).sum::<usize>().max(1);
        let mut out = Image::new(width, height);
        let mut y0 = 0;
        for p in parts {
            for y in 0..p.height {
                let row = &p.pixels[y * p.width..(y + 1) * p.width];
                out.pixels[(y0 + y) * width..(y0 + y) * width + p.width].copy_from_slice(row);
            }
            y0 += p.height;
        }
        out
    }

    pub fn write_png(&self, w: impl std::io::Write) -> Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(w, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header()?;
        let data: Vec<u8> = self.pixels.iter().flatten().copied().collect();
        wr.write_image_data(&data)?;
        wr.finish()
    }

    /// How many distinct colours, and the fraction of pixels that are not
    /// background (for "is it blank" checks).
    pub fn coverage(&self) -> (usize, f64) {
        let mut seen: Vec<Rgb> = self.pixels.clone();
        seen.sort_unstable();
        seen.dedup();
        let ink = self.pixels.iter().filter(|&&p| p != BACKGROUND).count();
        (seen.len(), ink as f64 / self.pixels.len().max(1) as f64)
    }
}

/// 3×5 glyphs, rows top to bottom, bit 2 = left column.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '_' => [0, 0, 0, 0, 7],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '/' => [1, 1, 2, 4, 4],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        _ => [0, 0, 0, 0, 0],
    }
}

/// Orthographic camera: image x along `ax`, image y (down) along −`ay`,
/// depth along `az` (towards the viewer).
#[derive(Debug, Clone, Copy)]
struct Camera {
    centre: Point3<f64>,
    ax: Vector3<f64>,
    ay: Vector3<f64>,
    az: Vector3<f64>,
    scale: f64,
    width: usize,
    height: usize,
    /// Normal of the principal plane, towards the viewer: cutaways drop
    /// what lies on its positive side.
    cut: Vector3<f64>,
}

const MARGIN: usize = 24;
/// View angles off the principal plane's normal, rad.
const TILT: f64 = 0.5;
const YAW: f64 = 0.3;
const TITLE: usize = 30;

impl Camera {
    /// Principal axes of `points`; `width` pixels across the longest.
    fn fit(points: &[Point3<f64>], width: usize) -> Camera {
        let n = points.len().max(1) as f64;
        let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
        let mut cov = Matrix3::zeros();
        for p in points {
            let d = p.coords - c;
            cov += d * d.transpose();
        }
        let e = cov.symmetric_eigen();
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
        let ax0: Vector3<f64> = e.eigenvectors.column(idx[0]).into();
        let ay0: Vector3<f64> = e.eigenvectors.column(idx[1]).into();
        let az0 = ax0.cross(&ay0).normalize();
        let ay0 = az0.cross(&ax0).normalize();
        // oblique: tilted about the long axis, then turned a little about
        // the vertical, so end rings and the sides of a loop show
        let tilt = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(ax0), TILT);
        let (ay1, az1) = (tilt * ay0, tilt * az0);
        let yaw = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(ay1), YAW);
        let (ax, ay, az) = (yaw * ax0, ay1, yaw * az1);
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in points {
            let d = p.coords - c;
            x0 = x0.min(d.dot(&ax));
            x1 = x1.max(d.dot(&ax));
            y0 = y0.min(d.dot(&ay));
            y1 = y1.max(d.dot(&ay));
        }
        let span_x = (x1 - x0).max(1e-9);
        let span_y = (y1 - y0).max(1e-9);
        let inner = width.saturating_sub(2 * MARGIN).max(16) as f64;
        let scale = inner / span_x;
        let height = ((span_y * scale).ceil() as usize + 2 * MARGIN + TITLE).max(120);
        // centre of the bounding box, not of the points
        let centre = Point3::from(c + ax * 0.5 * (x0 + x1) + ay * 0.5 * (y0 + y1));
        Camera {
            centre,
            ax,
            ay,
            az,
            scale,
            width,
            height,
            cut: if az0.dot(&az) >= 0.0 { az0 } else { -az0 },
        }
    }

    /// (x, y, depth) in pixels, y down; depth grows towards the viewer.
    fn project(&self, p: &Point3<f64>) -> (f64, f64, f64) {
        let d = p - self.centre;
        (
            0.5 * self.width as f64 + d.dot(&self.ax) * self.scale,
            0.5 * (self.height + TITLE) as f64 - d.dot(&self.ay) * self.scale,
            d.dot(&self.az),
        )
    }
}

struct Raster {
    img: Image,
    depth: Vec<f64>,
    cam: Camera,
}

impl Raster {
    fn new(cam: Camera) -> Raster {
        Raster {
            img: Image::new(cam.width, cam.height),
            depth: vec![f64::NEG_INFINITY; cam.width * cam.height],
            cam,
        }
    }

    /// A shaded triangle with the z-buffer.
    fn triangle(&mut self, p: [Point3<f64>; 3], colour: [f64; 3]) {
        let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
        let len = n.norm();
        if len == 0.0 {
            return;
        }
        let shade = 0.35 + 0.65 * (n.dot(&self.cam.az) / len).abs();
        let c: Rgb = [
            (colour[0] * shade).clamp(0.0, 255.0) as u8,
            (colour[1] * shade).clamp(0.0, 255.0) as u8,
            (colour[2] * shade).clamp(0.0, 255.0) as u8,
        ];
        let q = p.map(|x| self.cam.project(&x));
        let (w, h) = (self.img.width as i64, self.img.height as i64);
        let xmin = q
            .iter()
            .map(|v| v.0)
            .fold(f64::MAX, f64::min)
            .floor()
            .max(0.0) as i64;
        let xmax = (q.iter().map(|v| v.0).fold(f64::MIN, f64::max).ceil() as i64).min(w - 1);
        let ymin = q
            .iter()
            .map(|v| v.1)
            .fold(f64::MAX, f64::min)
            .floor()
            .max(0.0) as i64;
        let ymax = (q.iter().map(|v| v.1).fold(f64::MIN, f64::max).ceil() as i64).min(h - 1);
        let area = (q[1].0 - q[0].0) * (q[2].1 - q[0].1) - (q[2].0 - q[0].0) * (q[1].1 - q[0].1);
        if area.abs() < 1e-12 {
            return;
        }
        for y in ymin..=ymax {
            for x in xmin..=xmax {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((q[1].0 - px) * (q[2].1 - py) - (q[2].0 - px) * (q[1].1 - py)) / area;
                let w1 = ((q[2].0 - px) * (q[0].1 - py) - (q[0].0 - px) * (q[2].1 - py)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                    continue;
                }
                let z = w0 * q[0].2 + w1 * q[1].2 + w2 * q[2].2;
                let k = y as usize * self.img.width + x as usize;
                if z > self.depth[k] {
                    self.depth[k] = z;
                    self.img.pixels[k] = c;
                }
            }
        }
    }

    /// A line, `thick` pixels wide; with `depth_test`, hidden parts (more
    /// than `tol` behind the surface) are not drawn.
    fn line(
        &mut self,
        a: Point3<f64>,
        b: Point3<f64>,
        c: Rgb,
        thick: i64,
        depth_test: Option<f64>,
    ) {
        let (pa, pb) = (self.cam.project(&a), self.cam.project(&b));
        let steps = ((pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).ceil() as usize).max(1);
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            let x = pa.0 + t * (pb.0 - pa.0);
            let y = pa.1 + t * (pb.1 - pa.1);
            let z = pa.2 + t * (pb.2 - pa.2);
            let (xi, yi) = (x.floor() as i64, y.floor() as i64);
            if let Some(tol) = depth_test {
                if xi < 0
                    || yi < 0
                    || xi as usize >= self.img.width
                    || yi as usize >= self.img.height
                {
                    continue;
                }
                if z < self.depth[yi as usize * self.img.width + xi as usize] - tol {
                    continue;
                }
            }
            let r = thick / 2;
            self.img.rect(xi - r, yi - r, thick, thick, c);
        }
    }

    fn finish(mut self, title: &str) -> Image {
        self.img.text(MARGIN as i64, 8, title, 3, INK);
        self.img
    }
}

/// A perceptually ordered colour map (viridis, 5 stops).
pub fn colour_map(t: f64) -> [f64; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
}

/// Distinct colours for categories (groups, regions).
pub const PALETTE: [[f64; 3]; 10] = [
    [190.0, 190.0, 200.0],
    [230.0, 85.0, 60.0],
    [60.0, 160.0, 80.0],
    [60.0, 110.0, 210.0],
    [240.0, 190.0, 40.0],
    [150.0, 80.0, 190.0],
    [40.0, 190.0, 200.0],
    [240.0, 120.0, 190.0],
    [130.0, 90.0, 50.0],
    [120.0, 200.0, 60.0],
];

fn rgb(c: [f64; 3]) -> Rgb {
    [c[0] as u8, c[1] as u8, c[2] as u8]
}

/// Everything the previews draw.
pub struct Scene<'a> {
    pub mesh: &'a CaseMesh,
    /// Second bodies (a balloon), drawn in the groups picture.
    pub bodies: &'a [&'a CaseMesh],
    /// Centreline points, in order.
    pub centreline: &'a [Point3<f64>],
    pub width: usize,
}

impl Scene<'_> {
    fn camera(&self) -> Camera {
        Camera::fit(&self.mesh.vertices, self.width)
    }

    fn point(&self, v: u32) -> Point3<f64> {
        self.mesh.vertices[v as usize]
    }

    fn tri(&self, f: usize) -> [Point3<f64>; 3] {
        let t = self.mesh.faces[f];
        [self.point(t[0]), self.point(t[1]), self.point(t[2])]
    }

    /// Faces kept in a panel: all, or (cutaway) those whose centroid is not
    /// in front of the mid-plane.
    fn keep(&self, cam: &Camera, f: usize, cutaway: bool) -> bool {
        if !cutaway {
            return true;
        }
        let p = self.tri(f);
        let c = Point3::from((p[0].coords + p[1].coords + p[2].coords) / 3.0);
        (c - cam.centre).dot(&cam.cut) <= 0.0
    }

    /// Faces on a wall surface (whatever group they are in).
    fn faces_in(&self, surface: &str) -> Vec<usize> {
        self.mesh.faces_on(surface)
    }

    /// Legend swatches with labels along the bottom.
    fn legend(img: &mut Image, items: &[(String, [f64; 3])]) {
        let mut x = MARGIN as i64;
        let y = img.height as i64 - 20;
        for (name, c) in items {
            img.rect(x, y, 14, 14, rgb(*c));
            x = img.text(x + 20, y, name, 3, INK) + 16;
        }
    }

    /// Colour bar with its range along the bottom.
    fn colour_bar(img: &mut Image, lo: f64, hi: f64, unit: &str) {
        let y = img.height as i64 - 20;
        let x0 = MARGIN as i64;
        let label = |v: f64| {
            if (hi - lo).abs() < 1.0 {
                format!("{v:.4}")
            } else {
                format!("{v:.2}")
            }
        };
        let x = img.text(x0, y, &label(lo), 3, INK) + 8;
        for i in 0..200 {
            img.rect(x + i, y, 1, 15, rgb(colour_map(i as f64 / 199.0)));
        }
        img.text(x + 208, y, &format!("{} {unit}", label(hi)), 3, INK);
    }

    /// Boundary faces by group, outside and cutaway.
    pub fn groups(&self) -> Image {
        let cam = self.camera();
        let names: Vec<(u32, String)> = self
            .mesh
            .groups
            .iter()
            .filter(|g| g.dim == 2)
            .map(|g| (g.id, g.name.clone()))
            .collect();
        // a face's colour: the last of its groups in the list (contact and
        // painted groups over serosa and lumen)
        let colour_of = |f: usize| -> usize {
            names
                .iter()
                .enumerate()
                .filter(|(_, (id, _))| self.mesh.face_groups[f].contains(id))
                .map(|(k, _)| k)
                .last()
                .unwrap_or(0)
        };
        let panels: Vec<Image> = [false, true]
            .iter()
            .map(|&cut| {
                let mut r = Raster::new(cam);
                for f in 0..self.mesh.faces.len() {
                    if self.keep(&cam, f, cut) {
                        r.triangle(self.tri(f), PALETTE[colour_of(f) % PALETTE.len()]);
                    }
                }
                let title = if cut {
                    "BOUNDARY GROUPS - CUTAWAY"
                } else {
                    "BOUNDARY GROUPS - OUTSIDE"
                };
                r.finish(title)
            })
            .collect();
        let mut panels: Vec<Image> = panels;
        // the small groups (ends, contact, painted), seen through the wall
        let small: Vec<usize> = (0..names.len())
            .filter(|&k| !["lumen", "serosa"].contains(&names[k].1.as_str()))
            .collect();
        if !small.is_empty() {
            let mut r = Raster::new(cam);
            for f in 0..self.mesh.faces.len() {
                r.triangle(self.tri(f), [235.0, 235.0, 240.0]);
            }
            r.depth.iter_mut().for_each(|d| *d = f64::NEG_INFINITY);
            for f in 0..self.mesh.faces.len() {
                if let Some(&k) = small
                    .iter()
                    .rev()
                    .find(|&&k| self.mesh.face_groups[f].contains(&names[k].0))
                {
                    r.triangle(self.tri(f), PALETTE[k % PALETTE.len()]);
                }
            }
            panels.push(r.finish("ENDS, CONTACT AND PAINTED GROUPS - SEEN THROUGH THE WALL"));
        }
        // second bodies, inside the wall
        let mut body_legend = Vec::new();
        if !self.bodies.is_empty() {
            let mut r = Raster::new(cam);
            for f in 0..self.mesh.faces.len() {
                r.triangle(self.tri(f), [235.0, 235.0, 240.0]);
            }
            r.depth.iter_mut().for_each(|d| *d = f64::NEG_INFINITY);
            let mut k = names.len();
            for b in self.bodies {
                for g in b.groups.iter().filter(|g| g.dim == 2) {
                    let c = PALETTE[k % PALETTE.len()];
                    for (f, t) in b.faces.iter().enumerate() {
                        if b.face_groups[f].contains(&g.id) {
                            let p = t.map(|v| b.vertices[v as usize]);
                            r.triangle(p, c);
                        }
                    }
                    body_legend.push((g.name.clone(), c));
                    k += 1;
                }
            }
            panels.push(r.finish("SECOND BODIES - SEEN THROUGH THE WALL"));
        }
        let mut img = Image::stack(panels);
        let mut legend = Image::new(img.width, 34);
        Self::legend(
            &mut legend,
            &names
                .iter()
                .enumerate()
                .map(|(k, (_, n))| (n.clone(), PALETTE[k % PALETTE.len()]))
                .chain(body_legend)
                .collect::<Vec<_>>(),
        );
        img = Image::stack(vec![img, legend]);
        img
    }

    /// The centreline (red, always on top) over a pale, see-through wall.
    pub fn centreline(&self) -> Image {
        let cam = self.camera();
        let mut r = Raster::new(cam);
        for f in self.faces_in("lumen") {
            r.triangle(self.tri(f), [120.0, 150.0, 200.0]);
        }
        // translucent: wash the surface towards white
        for p in r.img.pixels.iter_mut() {
            if *p != BACKGROUND {
                *p = p.map(|c| (0.35 * c as f64 + 0.65 * 255.0) as u8);
            }
        }
        for w in self.centreline.windows(2) {
            r.line(w[0], w[1], [200, 30, 30], 3, None);
        }
        if let (Some(a), Some(b)) = (self.centreline.first(), self.centreline.last()) {
            let (pa, pb) = (cam.project(a), cam.project(b));
            r.img
                .rect(pa.0 as i64 - 5, pa.1 as i64 - 5, 11, 11, rgb(PALETTE[2]));
            r.img
                .rect(pb.0 as i64 - 5, pb.1 as i64 - 5, 11, 11, rgb(PALETTE[1]));
        }
        let mut img = r.finish("CENTRELINE OVER THE LUMEN");
        Self::legend(
            &mut img,
            &[
                ("CENTRELINE".into(), [200.0, 30.0, 30.0]),
                ("INLET END".into(), PALETTE[2]),
                ("OUTLET END".into(), PALETTE[1]),
            ],
        );
        img
    }

    /// Short strokes of two fibre families at serosa nodes facing the camera.
    pub fn fibres(&self) -> Image {
        let cam = self.camera();
        let serosa = self.faces_in("serosa");
        let mut nodes: Vec<u32> = serosa.iter().flat_map(|&f| self.mesh.faces[f]).collect();
        nodes.sort_unstable();
        nodes.dedup();
        let edge = {
            let mut sum = 0.0;
            for &f in serosa.iter().take(2000) {
                let p = self.tri(f);
                sum += (p[1] - p[0]).norm();
            }
            sum / serosa.len().clamp(1, 2000) as f64
        };
        let families = [
            ("fibre_l", "fibre_c", "FIBRES: L AND C"),
            ("fibre_d1", "fibre_d2", "FIBRES: D1 AND D2"),
        ];
        let colours = [[30u8, 80, 200], [210, 40, 40]];
        let panels =
            families
                .iter()
                .map(|(a, b, title)| {
                    let mut r = Raster::new(cam);
                    for &f in &serosa {
                        r.triangle(self.tri(f), [225.0, 225.0, 225.0]);
                    }
                    let step = (nodes.len() / 1500).max(1);
                    for (k, name) in [a, b].iter().enumerate() {
                        let Some(field) = self.mesh.fields.iter().find(|x| {
                            x.name == **name && x.location == crate::bundle::Location::Point
                        }) else {
                            continue;
                        };
                        for &v in nodes.iter().step_by(step) {
                            let d = &field.data[3 * v as usize..3 * v as usize + 3];
                            let d = Vector3::new(d[0], d[1], d[2]) * (0.45 * edge.max(1e-6) * 2.0);
                            let p = self.point(v);
                            r.line(p - d, p + d, colours[k], 2, Some(0.3 * edge));
                        }
                    }
                    r.finish(title)
                })
                .collect::<Vec<_>>();
        let mut img = Image::stack(panels);
        let mut legend = Image::new(img.width, 34);
        Self::legend(
            &mut legend,
            &[
                ("L / D1".into(), [30.0, 80.0, 200.0]),
                ("C / D2".into(), [210.0, 40.0, 40.0]),
            ],
        );
        img = Image::stack(vec![img, legend]);
        img
    }

    /// A point field as colours on the serosa (outside) and lumen (cutaway).
    pub fn scalar(&self, name: &str, title: &str, unit: &str) -> Option<Image> {
        let field = self.mesh.fields.iter().find(|x| {
            x.name == name && x.location == crate::bundle::Location::Point && x.components == 1
        })?;
        let cam = self.camera();
        let v = &field.data;
        let (lo, hi) = v
            .iter()
            .filter(|x| x.is_finite())
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let span = if hi > lo { hi - lo } else { 1.0 };
        let panels = [false, true]
            .iter()
            .map(|&cut| {
                let mut r = Raster::new(cam);
                for f in 0..self.mesh.faces.len() {
                    if self.keep(&cam, f, cut) {
                        let t = self.mesh.faces[f];
                        let m = t.iter().map(|&k| v[k as usize]).sum::<f64>() / 3.0;
                        r.triangle(self.tri(f), colour_map((m - lo) / span));
                    }
                }
                r.finish(&format!("{title}{}", if cut { " - CUTAWAY" } else { "" }))
            })
            .collect();
        let mut img = Image::stack(panels);
        let mut bar = Image::new(img.width, 34);
        Self::colour_bar(&mut bar, lo, hi, unit);
        img = Image::stack(vec![img, bar]);
        Some(img)
    }

    /// Boundary faces coloured by the region of their cell, outside and
    /// cutaway (a lumen-side patch shows in the cutaway).
    pub fn regions(&self) -> Image {
        let cam = self.camera();
        let region = self
            .mesh
            .fields
            .iter()
            .find(|x| x.name == "region" && x.location == crate::bundle::Location::Cell);
        let cells = self.mesh.face_cells_dolfin();
        let region_of = |f: usize| -> usize {
            match (region, cells[f]) {
                (Some(r), Some((c, _))) => r.data[c] as usize,
                _ => 0,
            }
        };
        let mut present: Vec<usize> = (0..self.mesh.faces.len()).map(region_of).collect();
        present.sort_unstable();
        present.dedup();
        let panels = [false, true]
            .iter()
            .map(|&cut| {
                let mut r = Raster::new(cam);
                for f in 0..self.mesh.faces.len() {
                    if self.keep(&cam, f, cut) {
                        r.triangle(self.tri(f), PALETTE[region_of(f) % PALETTE.len()]);
                    }
                }
                r.finish(if cut {
                    "REGIONS - CUTAWAY"
                } else {
                    "REGIONS - OUTSIDE"
                })
            })
            .collect();
        let mut img = Image::stack(panels);
        let mut legend = Image::new(img.width, 34);
        Self::legend(
            &mut legend,
            &present
                .iter()
                .map(|&k| {
                    (
                        crate::regions::NAMES
                            .get(k)
                            .copied()
                            .unwrap_or("?")
                            .to_string(),
                        PALETTE[k % PALETTE.len()],
                    )
                })
                .collect::<Vec<_>>(),
        );
        img = Image::stack(vec![img, legend]);
        img
    }

    /// Every preview: (file name, image).
    pub fn all(&self) -> Vec<(&'static str, Image)> {
        let mut out = vec![
            ("groups.png", self.groups()),
            ("centreline.png", self.centreline()),
            ("fibres.png", self.fibres()),
        ];
        if let Some(i) = self.scalar("s", "ARC LENGTH S", "CM") {
            out.push(("s.png", i));
        }
        if let Some(i) = self.scalar("epsilon_i", "ICC EXCITABILITY EPSILON_I", "") {
            out.push(("epsilon_i.png", i));
        }
        out.push(("regions.png", self.regions()));
        out
    }
}

/// A space–time map (the view manometry gives): one row per probe (top:
/// the most proximal), one column per time sample, coloured by value
/// between `lo` and `hi`; labelled with the probes' s (cm) and the time
/// span (s), above a colour bar labelled with `unit`.
pub fn space_time_map(
    title: &str,
    values: &[Vec<f64>],
    times: &[f64],
    probe_s: &[f64],
    lo: f64,
    hi: f64,
    unit: &str,
) -> Image {
    let np = values.len().max(1);
    let nt = times.len().max(1);
    let cw = (1000 / nt).max(1);
    let rh = (360 / np).clamp(4, 24);
    let (left, top) = (120usize, 40usize);
    let w = left + nt * cw + 30;
    let h = top + np * rh + 80;
    let mut img = Image::new(w, h);
    img.text(MARGIN as i64, 8, title, 3, INK);
    let span = if hi > lo { hi - lo } else { 1.0 };
    for (p, row) in values.iter().enumerate() {
        for (k, &v) in row.iter().enumerate().take(nt) {
            let c = rgb(colour_map((v - lo) / span));
            img.rect(
                (left + k * cw) as i64,
                (top + p * rh) as i64,
                cw as i64,
                rh as i64,
                c,
            );
        }
    }
    let label = |v: f64| format!("{v:.1}");
    if let (Some(a), Some(b)) = (probe_s.first(), probe_s.last()) {
        img.text(8, top as i64, &format!("S {} CM", label(*a)), 2, INK);
        img.text(
            8,
            (top + np * rh) as i64 - 10,
            &format!("S {} CM", label(*b)),
            2,
            INK,
        );
    }
    let y = (top + np * rh + 8) as i64;
    if let (Some(a), Some(b)) = (times.first(), times.last()) {
        img.text(left as i64, y, &format!("T {}", label(*a)), 2, INK);
        let txt = format!("T {} S", label(*b));
        img.text((w - 30) as i64 - 8 * txt.len() as i64, y, &txt, 2, INK);
    }
    let mut bar = Image::new(w, 34);
    Scene::colour_bar(&mut bar, lo, hi, unit);
    Image::stack(vec![img, bar])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::{Field, Location};
    use crate::samples::{swept_annulus_tets, Centreline};

    #[test]
    fn camera_sees_a_u_loop_in_its_plane_and_pictures_are_not_blank() {
        let a = Centreline::U {
            limb: 6.0,
            bend: 1.9,
        };
        let m = swept_annulus_tets(&a, 1.0, 1.3, 1, 24, 60);
        let cam = Camera::fit(&m.vertices, 600);
        // the U lies in z = 0: the camera looks at it from above, obliquely
        let want = TILT.cos() * YAW.cos();
        assert!((cam.az.z.abs() - want).abs() < 1e-6, "{:?}", cam.az);
        let s: Vec<f64> = m.vertices.iter().map(|p| a.project(p).0).collect();
        let cm = CaseMesh::assemble(
            &m,
            &vec![0; m.tets.len()],
            &["healthy"],
            &[],
            vec![Field {
                name: "s".into(),
                location: Location::Point,
                components: 1,
                data: s,
            }],
        );
        let line: Vec<Point3<f64>> = (0..50)
            .map(|k| a.eval(a.length() * k as f64 / 49.0).0)
            .collect();
        let sc = Scene {
            mesh: &cm,
            bodies: &[],
            centreline: &line,
            width: 600,
        };
        for (name, img) in sc.all() {
            let (colours, ink) = img.coverage();
            assert!(
                colours > 8 && ink > 0.1,
                "{name}: {colours} colours, {ink} covered"
            );
            let mut png = Vec::new();
            img.write_png(&mut png).unwrap();
            assert_eq!(&png[1..4], b"PNG");
        }
        // the s map runs from the colour map's start to its end
        let img = sc.scalar("s", "S", "CM").unwrap();
        let lo = rgb(colour_map(0.0));
        let hi = rgb(colour_map(1.0));
        assert!(img
            .pixels
            .iter()
            .any(|p| p.iter().zip(lo).all(|(a, b)| a.abs_diff(b) < 40)));
        assert!(img
            .pixels
            .iter()
            .any(|p| p.iter().zip(hi).all(|(a, b)| a.abs_diff(b) < 60)));
    }
}
