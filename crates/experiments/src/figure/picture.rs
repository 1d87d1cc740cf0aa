//! Pictures (rendered scenes, reconstructions) as an SVG: rows of PNG panels (the `png` crate),
//! each row and panel with a caption drawn by `plotters`.
//!
//! plotters' own bitmap element would bring the `image` crate and writes the panels as a
//! `data:png` URL, which is not a media type; so the panels are encoded here and placed into the
//! finished SVG as `<image>` elements with `data:image/png;base64` URLs, which every SVG viewer
//! shows, also when the SVG itself is shown as an image (a Markdown report), where a link to a
//! separate PNG file would not load.

use std::fmt::Write as _;

use base64::Engine as _;
use plotters::prelude::*;

use super::drawing_error;
use crate::error::Context;

const FONT: &str = "sans-serif";
const MARGIN: usize = 10;
const GAP: usize = 8;
const TITLE_H: usize = 30;
const ROW_CAPTION_H: usize = 20;
const CAPTION_H: usize = 18;
/// Rough width of a caption character at the captions' size, for the layout only.
const CHAR_W: usize = 6;

/// An 8-bit RGB image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width · height · 3` bytes.
    pub rgb: Vec<u8>,
}

impl RgbImage {
    /// An image of `rgb` (`width · height · 3` bytes).
    pub fn new(width: usize, height: usize, rgb: Vec<u8>) -> crate::Result<Self> {
        if width == 0 || height == 0 || rgb.len() != width * height * 3 {
            return Err(crate::Error::PictureSize {
                width,
                height,
                bytes: rgb.len(),
            });
        }
        Ok(Self { width, height, rgb })
    }

    /// Nearest-neighbour upscaling by an integer factor `k` (at least 1).
    pub fn upscale(&self, k: usize) -> RgbImage {
        let k = k.max(1);
        let (w, h) = (self.width * k, self.height * k);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for row in 0..h {
            for col in 0..w {
                let i = ((row / k) * self.width + col / k) * 3;
                rgb.extend_from_slice(&self.rgb[i..i + 3]);
            }
        }
        RgbImage {
            width: w,
            height: h,
            rgb,
        }
    }

    /// The image as PNG bytes.
    pub fn to_png(&self) -> crate::Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut writer = enc.write_header().context("writing a PNG header")?;
            writer
                .write_image_data(&self.rgb)
                .context("writing PNG data")?;
        }
        Ok(out)
    }
}

/// One panel and the caption under it.
#[derive(Clone, Debug)]
pub struct Picture {
    /// Caption under the panel (may be empty).
    pub caption: String,
    /// The panel.
    pub image: RgbImage,
}

/// A row of panels with a caption above it.
#[derive(Clone, Debug)]
pub struct PictureRow {
    /// Caption above the row (may be empty).
    pub caption: String,
    /// The panels, left to right.
    pub pictures: Vec<Picture>,
}

/// Rows of panels under a title, each panel drawn `scale × scale` pixels per image pixel.
#[derive(Clone, Debug)]
pub struct PictureGrid {
    /// Title above the grid.
    pub title: String,
    /// Integer upscaling of every panel.
    pub scale: usize,
    /// The rows, top to bottom.
    pub rows: Vec<PictureRow>,
}

/// Where each panel and text goes: (x, y) of each text and of each (upscaled) panel.
struct Layout {
    size: (u32, u32),
    texts: Vec<(String, (i32, i32), u32)>,
    panels: Vec<((usize, usize), RgbImage)>,
}

fn layout(g: &PictureGrid) -> Layout {
    let mut texts = vec![(g.title.clone(), (MARGIN as i32, 8), 18)];
    let mut panels = Vec::new();
    let mut y = TITLE_H;
    let mut width = MARGIN + g.title.chars().count() * 9 + MARGIN;
    for row in &g.rows {
        if !row.caption.is_empty() {
            texts.push((row.caption.clone(), (MARGIN as i32, y as i32 + 2), 14));
            width = width.max(2 * MARGIN + row.caption.chars().count() * CHAR_W);
            y += ROW_CAPTION_H;
        }
        let mut x = MARGIN;
        let mut row_h = 0;
        for p in &row.pictures {
            let img = p.image.upscale(g.scale);
            let cell_w = img.width.max(p.caption.chars().count() * CHAR_W);
            if !p.caption.is_empty() {
                let cy = y + img.height + 3;
                texts.push((p.caption.clone(), (x as i32, cy as i32), 12));
            }
            row_h = row_h.max(img.height);
            panels.push(((x, y), img));
            x += cell_w + GAP;
        }
        width = width.max(x - GAP + MARGIN);
        let captions = row.pictures.iter().any(|p| !p.caption.is_empty());
        y += row_h + if captions { CAPTION_H } else { 0 } + GAP;
    }
    Layout {
        size: (width as u32, (y + MARGIN) as u32),
        texts,
        panels,
    }
}

/// The SVG of `g`: captions drawn by plotters, then the panels as embedded PNGs.
pub(super) fn grid_svg(g: &PictureGrid, figure: &str) -> crate::Result<String> {
    if g.rows.iter().all(|r| r.pictures.is_empty()) {
        return Err(crate::Error::NothingToDraw { what: "pictures" });
    }
    let l = layout(g);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, l.size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| drawing_error(figure, e))?;
        for (text, pos, size) in &l.texts {
            root.draw(&Text::new(
                text.as_str(),
                *pos,
                (FONT, *size).into_font().color(&BLACK),
            ))
            .map_err(|e| drawing_error(figure, e))?;
        }
        root.present().map_err(|e| drawing_error(figure, e))?;
    }
    let mut images = String::new();
    for ((x, y), img) in &l.panels {
        let data = base64::engine::general_purpose::STANDARD.encode(img.to_png()?);
        let _ = writeln!(
            images,
            r#"<image x="{x}" y="{y}" width="{}" height="{}" href="data:image/png;base64,{data}"/>"#,
            img.width, img.height
        );
    }
    let end = svg
        .rfind("</svg>")
        .ok_or_else(|| drawing_error(figure, "plotters' SVG has no closing tag"))?;
    svg.insert_str(end, &images);
    Ok(svg)
}

/// The panels embedded in an SVG written by [`grid_svg`]: (x, y, image) each, decoded.
#[cfg(test)]
pub(crate) fn embedded(svg: &str) -> Vec<(usize, usize, RgbImage)> {
    let attr = |tag: &str, name: &str| -> String {
        let start = tag.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        tag[start..start + tag[start..].find('"').unwrap()].to_string()
    };
    svg.split("<image ")
        .skip(1)
        .map(|tag| {
            // A leading space, so that the first attribute is found like the others.
            let tag = &format!(" {}", &tag[..tag.find("/>").unwrap()]);
            let href = attr(tag, "href");
            let data = href.strip_prefix("data:image/png;base64,").unwrap();
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(data)
                .unwrap();
            let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
                .read_info()
                .unwrap();
            let mut buf = vec![0; reader.output_buffer_size()];
            let info = reader.next_frame(&mut buf).unwrap();
            assert_eq!(info.color_type, png::ColorType::Rgb);
            buf.truncate(info.buffer_size());
            let img = RgbImage::new(info.width as usize, info.height as usize, buf).unwrap();
            (
                attr(tag, "x").parse().unwrap(),
                attr(tag, "y").parse().unwrap(),
                img,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(w: usize, h: usize) -> RgbImage {
        let rgb = (0..w * h)
            .flat_map(|i| {
                let v = if (i % w + i / w).is_multiple_of(2) {
                    250
                } else {
                    10
                };
                [v, 100, 255 - v]
            })
            .collect();
        RgbImage::new(w, h, rgb).unwrap()
    }

    #[test]
    fn the_grid_embeds_each_panel_exactly_with_its_captions() {
        let (a, b) = (checker(3, 2), checker(4, 4));
        let g = PictureGrid {
            title: "scenes".into(),
            scale: 3,
            rows: vec![
                PictureRow {
                    caption: "ground truth".into(),
                    pictures: vec![
                        Picture {
                            caption: "scene 0".into(),
                            image: a.clone(),
                        },
                        Picture {
                            caption: "scene 1 & <2>".into(),
                            image: b.clone(),
                        },
                    ],
                },
                PictureRow {
                    caption: "NFMP".into(),
                    pictures: vec![Picture {
                        caption: String::new(),
                        image: a.clone(),
                    }],
                },
            ],
        };
        let svg = grid_svg(&g, "g").unwrap();
        for s in [
            "scenes",
            "ground truth",
            "scene 0",
            "NFMP",
            "scene 1 &amp; &lt;2&gt;",
        ] {
            assert!(svg.contains(s), "`{s}` missing");
        }
        let panels = embedded(&svg);
        assert_eq!(panels.len(), 3);
        assert_eq!(panels[0].2, a.upscale(3));
        assert_eq!(panels[1].2, b.upscale(3));
        assert_eq!(panels[2].2, a.upscale(3));
        // Panels of a row share a top edge; the second row starts below the first's captions.
        assert_eq!(panels[0].1, panels[1].1);
        assert!(panels[2].1 > panels[1].1 + 12 + CAPTION_H);
        // Each panel lies inside the picture.
        let size = layout(&g).size;
        for (x, y, img) in &panels {
            assert!(x + img.width <= size.0 as usize && y + img.height <= size.1 as usize);
        }
    }

    #[test]
    fn upscaling_repeats_each_pixel() {
        let a = checker(2, 1);
        let u = a.upscale(2);
        assert_eq!((u.width, u.height), (4, 2));
        assert_eq!(&u.rgb[0..3], &a.rgb[0..3]);
        assert_eq!(&u.rgb[3..6], &a.rgb[0..3]);
        assert_eq!(&u.rgb[6..9], &a.rgb[3..6]);
        assert_eq!(&u.rgb[12..15], &a.rgb[0..3]);
    }

    #[test]
    fn an_image_of_the_wrong_length_is_refused() {
        assert!(matches!(
            RgbImage::new(2, 2, vec![0; 11]),
            Err(crate::Error::PictureSize {
                width: 2,
                height: 2,
                bytes: 11
            })
        ));
    }
}
