//! The plan of one submission: which silhouettes fold into the main pass and which go on the
//! atlas (and where), the boxes the resolve shades and the frame copy reads, and the layout
//! of the readback buffer. Planning grows the targets and buffers the submission needs.

use super::atlas::Placement;
use super::readback::{union_region, ReadbackLayout};
use super::{WgpuRenderer, NEAR};
use crate::render::{
    canvas, object_region, region_inside_image, validate_scene, Region, RenderError, RenderScene,
};
use bico_dataset::Intrinsics;

/// What one submission draws and where its results land.
pub(super) struct Plan {
    /// The main pass is drawn and the frame read back.
    pub want_frame: bool,
    /// The main pass goes through the visibility buffer.
    pub vis: bool,
    /// The image's intrinsics.
    pub k: Intrinsics,
    /// The silhouette canvas's intrinsics and the image's offset on it.
    pub ck: Intrinsics,
    pub ox: u32,
    pub oy: u32,
    /// Silhouettes of objects `0..n_sil`.
    pub n_sil: usize,
    /// Per silhouette: its image region and first word in the fold buffer, when folded.
    pub folded: Vec<Option<(Region, u32)>>,
    /// Per silhouette: its canvas region, when it goes on the atlas (and is not empty).
    pub regions: Vec<Option<Region>>,
    /// Words of the fold buffer in use.
    pub fold_words: u64,
    /// Atlas placement of each region, and each atlas page's used height.
    pub places: Vec<Placement>,
    pub pages: Vec<u32>,
    /// The visibility buffer's resolve: each object's projected box in the image (empty
    /// without a frame).
    pub shade_regions: Vec<Option<Region>>,
    /// The box of the frame target that is read back (outside it the target keeps its clear
    /// value, the background, since the regions are conservative).
    pub used: Option<Region>,
    pub layout: ReadbackLayout,
}

impl WgpuRenderer {
    /// Checks `scene`, makes the targets, atlas, fold and readback buffers the submission
    /// needs, and plans it (see [`WgpuRenderer::render_impl`]).
    pub(super) fn plan(
        &mut self,
        scene: &RenderScene,
        want_frame: bool,
        n_sil: usize,
        canvas_scale: u32,
        fold: bool,
    ) -> Result<Plan, RenderError> {
        validate_scene(scene, self.meshes.len())?;
        let k = scene.camera;
        let n_sil = n_sil.min(scene.objects.len());
        let limit = self.device.limits().max_texture_dimension_2d;
        if want_frame {
            self.ensure_targets(k.width, k.height)?;
        }
        let (ck, ox, oy) = canvas(&k, canvas_scale)?;
        if n_sil > 0 && (ck.width > limit || ck.height > limit) {
            return Err(RenderError::BadScene(format!(
                "silhouette canvas {}×{} exceeds the adapter's limit {limit}",
                ck.width, ck.height
            )));
        }
        let fold = fold && want_frame && self.forward.fold.is_some();
        let (folded, regions, fold_words) = self.split_silhouettes(scene, &k, &ck, n_sil, fold);
        let (places, pages) = self.pack_atlas(&regions, limit);
        let shade_regions = if want_frame {
            self.image_regions(scene)
        } else {
            Vec::new()
        };
        let used = union_region(&shade_regions);
        let layout = ReadbackLayout::new(want_frame, used, fold_words, &regions);
        self.ensure_readback(layout.total);
        if fold_words > 0 {
            self.ensure_fold(4 * fold_words);
        }
        Ok(Plan {
            want_frame,
            vis: want_frame && self.use_vis,
            k,
            ck,
            ox,
            oy,
            n_sil,
            folded,
            regions,
            fold_words,
            places,
            pages,
            shade_regions,
            used,
            layout,
        })
    }

    /// Sorts the silhouettes of objects `0..n_sil`: folded (when `fold`) where the object's
    /// silhouette lies wholly inside the image, with its image region and first fold word,
    /// else its canvas region for the atlas. Returns both lists and the fold words in use.
    #[allow(clippy::type_complexity)]
    fn split_silhouettes(
        &self,
        scene: &RenderScene,
        k: &Intrinsics,
        ck: &Intrinsics,
        n_sil: usize,
        fold: bool,
    ) -> (Vec<Option<(Region, u32)>>, Vec<Option<Region>>, u64) {
        let mut folded: Vec<Option<(Region, u32)>> = vec![None; n_sil];
        let mut regions: Vec<Option<Region>> = vec![None; n_sil];
        let mut fold_words = 0u64;
        for i in 0..n_sil {
            let o = &scene.objects[i];
            let prep = &self.meshes[o.mesh_index].prep;
            match fold
                .then(|| region_inside_image(k, prep, &o.pose, NEAR))
                .flatten()
            {
                Some(r) => {
                    folded[i] = Some((r, fold_words as u32));
                    fold_words += r.w as u64 * r.h as u64;
                }
                None => regions[i] = object_region(ck, prep, &o.pose),
            }
        }
        (folded, regions, fold_words)
    }

    /// Each object's projected box in the image.
    fn image_regions(&self, scene: &RenderScene) -> Vec<Option<Region>> {
        scene
            .objects
            .iter()
            .map(|o| object_region(&scene.camera, &self.meshes[o.mesh_index].prep, &o.pose))
            .collect()
    }
}
