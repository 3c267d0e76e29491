//! The figure data model: plain values, no drawing types.

/// An sRGB colour, 8 bits per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rgb {
    /// Red.
    pub r: u8,
    /// Green.
    pub g: u8,
    /// Blue.
    pub b: u8,
}

impl Rgb {
    /// A colour from its three channels.
    pub const fn new(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b }
    }
}

/// How a [`Series`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Style {
    /// A solid polyline.
    #[default]
    Line,
    /// A dashed polyline (used for desired trajectories).
    Dashed,
    /// Filled circular markers only.
    Points,
    /// A solid polyline with a sparse set of markers on it.
    LineWithMarkers,
}

/// One named data series of a [`Panel`].
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text; an empty name keeps the series out of the legend.
    pub name: String,
    /// Points in data coordinates, in drawing order. Non-finite points break the line.
    pub points: Vec<(f64, f64)>,
    /// Line and marker colour.
    pub color: Rgb,
    /// Line or marker style.
    pub style: Style,
    /// Line width (or marker radius for [`Style::Points`]) in output pixels.
    pub width_px: u32,
}

impl Series {
    /// Default line width in output pixels (the PNG is about twice screen resolution).
    pub const DEFAULT_WIDTH_PX: u32 = 3;

    /// A solid line.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>, color: Rgb) -> Self {
        Self {
            name: name.into(),
            points,
            color,
            style: Style::Line,
            width_px: Self::DEFAULT_WIDTH_PX,
        }
    }

    /// A dashed line.
    pub fn dashed(name: impl Into<String>, points: Vec<(f64, f64)>, color: Rgb) -> Self {
        Self::line(name, points, color).with_style(Style::Dashed)
    }

    /// Markers only.
    pub fn points(name: impl Into<String>, points: Vec<(f64, f64)>, color: Rgb) -> Self {
        Self::line(name, points, color)
            .with_style(Style::Points)
            .with_width_px(4)
    }

    /// Replaces the style.
    pub fn with_style(mut self, style: Style) -> Self {
        self.style = style;
        self
    }

    /// Replaces the line width (marker radius for [`Style::Points`]).
    pub fn with_width_px(mut self, width_px: u32) -> Self {
        self.width_px = width_px;
        self
    }
}

/// Text, arrows and circles drawn on top of a panel's series, in data coordinates.
///
/// Circles and arrow heads are sized in pixels so they stay round and readable whatever the
/// axis scales; this is what a graph drawing (nodes and directed edges) needs.
#[derive(Debug, Clone, PartialEq)]
pub enum Annotation {
    /// Text centred on a point.
    Text {
        /// Anchor (centre of the text) in data coordinates.
        at: (f64, f64),
        /// The text.
        text: String,
        /// Text colour.
        color: Rgb,
        /// Font size relative to the panel's tick labels (1.0 = same size).
        scale: f64,
    },
    /// A straight arrow from `from` to `to` with a filled head at `to`.
    Arrow {
        /// Tail in data coordinates.
        from: (f64, f64),
        /// Tip in data coordinates.
        to: (f64, f64),
        /// Line and head colour.
        color: Rgb,
        /// Line width in pixels.
        width_px: u32,
        /// Pixels cut off both ends, e.g. the radius of the node circles it connects.
        trim_px: u32,
    },
    /// A circle of fixed pixel radius.
    Circle {
        /// Centre in data coordinates.
        center: (f64, f64),
        /// Radius in pixels.
        radius_px: u32,
        /// Outline colour.
        color: Rgb,
        /// Fill colour; `None` draws only the outline.
        fill: Option<Rgb>,
    },
}

impl Annotation {
    /// Text centred at `at`, same size as tick labels.
    pub fn text(at: (f64, f64), text: impl Into<String>, color: Rgb) -> Self {
        Self::Text {
            at,
            text: text.into(),
            color,
            scale: 1.0,
        }
    }

    /// An arrow from `from` to `to`, 3 px wide, not trimmed.
    pub fn arrow(from: (f64, f64), to: (f64, f64), color: Rgb) -> Self {
        Self::Arrow {
            from,
            to,
            color,
            width_px: 3,
            trim_px: 0,
        }
    }

    /// A circle outline of `radius_px` pixels.
    pub fn circle(center: (f64, f64), radius_px: u32, color: Rgb) -> Self {
        Self::Circle {
            center,
            radius_px,
            color,
            fill: None,
        }
    }

    /// Data-space points the annotation must keep visible when ranges are computed.
    pub(crate) fn anchor_points(&self) -> Vec<(f64, f64)> {
        match self {
            Self::Text { at, .. } => vec![*at],
            Self::Arrow { from, to, .. } => vec![*from, *to],
            Self::Circle { center, .. } => vec![*center],
        }
    }
}

/// One set of axes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Caption above the axes (may be empty).
    pub title: String,
    /// X-axis label, with units, e.g. `"t [s]"`.
    pub x_label: String,
    /// Y-axis label, with units, e.g. `"θ [rad]"`.
    pub y_label: String,
    /// Data series, drawn in order (later on top).
    pub series: Vec<Series>,
    /// Annotations, drawn after all series.
    pub annotations: Vec<Annotation>,
    /// One data unit has the same length on both axes (for x–y trajectories and graphs).
    pub equal_aspect: bool,
    /// Fixed x range; `None` computes it from the data with a small margin.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; `None` computes it from the data with a small margin.
    pub y_range: Option<(f64, f64)>,
    /// Logarithmic y axis; points with y ≤ 0 are gaps.
    pub log_y: bool,
    /// Hide ticks, grid and axis labels (for graph drawings).
    pub hide_axes: bool,
}

impl Panel {
    /// An empty panel with a title and axis labels.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }

    /// Adds a series.
    pub fn with_series(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// Adds an annotation.
    pub fn with_annotation(mut self, annotation: Annotation) -> Self {
        self.annotations.push(annotation);
        self
    }

    /// Makes one data unit equally long on both axes.
    pub fn with_equal_aspect(mut self) -> Self {
        self.equal_aspect = true;
        self
    }

    /// Fixes the x range.
    pub fn with_x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    /// Fixes the y range.
    pub fn with_y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// Uses a logarithmic y axis.
    pub fn with_log_y(mut self) -> Self {
        self.log_y = true;
        self
    }

    /// Hides ticks, grid and axis labels.
    pub fn with_hidden_axes(mut self) -> Self {
        self.hide_axes = true;
        self
    }
}

/// A titled grid of panels, filled row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Title at the top of the figure (may be empty).
    pub title: String,
    /// Panels, laid out left to right, top to bottom.
    pub panels: Vec<Panel>,
    /// Number of panel columns (≥ 1); rows follow from the number of panels.
    pub columns: usize,
    /// Output width in pixels (PNG pixels and SVG user units).
    pub width_px: u32,
    /// Output height in pixels.
    pub height_px: u32,
}

impl Default for Figure {
    fn default() -> Self {
        Self {
            title: String::new(),
            panels: Vec::new(),
            columns: 1,
            width_px: Self::DEFAULT_WIDTH_PX,
            height_px: Self::DEFAULT_HEIGHT_PX,
        }
    }
}

impl Figure {
    /// Default width: about twice a typical on-screen figure, so text stays crisp.
    pub const DEFAULT_WIDTH_PX: u32 = 1600;
    /// Default height.
    pub const DEFAULT_HEIGHT_PX: u32 = 1000;
    /// Smallest accepted width or height.
    pub const MIN_SIDE_PX: u32 = 200;

    /// An empty one-column figure of the default size.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }

    /// Adds a panel.
    pub fn with_panel(mut self, panel: Panel) -> Self {
        self.panels.push(panel);
        self
    }

    /// Sets the number of columns.
    pub fn with_columns(mut self, columns: usize) -> Self {
        self.columns = columns;
        self
    }

    /// Sets the output size in pixels.
    pub fn with_size_px(mut self, width_px: u32, height_px: u32) -> Self {
        self.width_px = width_px;
        self.height_px = height_px;
        self
    }
}
