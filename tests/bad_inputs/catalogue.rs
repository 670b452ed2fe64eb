//! The catalogue of bad inputs (issue 18): meshes (PLY, OBJ, glTF, STL), images, BOP JSON,
//! results CSVs, generation recipes, study recipes and checkpoints, each given to the `bico`
//! binary. Every case must exit non-zero without a panic (no exit 101, no "panicked"), print a
//! message that names the file and what is wrong, and leave every file and folder under the
//! fixture exactly as it was (the whole tree is compared, bytes and all, before and after).
//!
//! A case is a row of [`cases`]: a name, the strings its output must contain, and a function
//! that writes the bad input into a fresh copy of the fixture and returns the command line.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bico_dataset::bop::results::RESULTS_HEADER;
use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage};

use super::{bico, fixture, row, text, truncate, write_cube, Fixture};

/// Every file (with its bytes) and every folder (as `None`) under `dir`.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Option<Vec<u8>>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                out.insert(p.clone(), None);
                stack.push(p);
            } else {
                out.insert(p.clone(), Some(std::fs::read(&p).unwrap()));
            }
        }
    }
    out
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

const SCENE: &str = "test/000001";

impl Fixture {
    fn scene(&self, rel: &str) -> PathBuf {
        self.data.join(SCENE).join(rel)
    }

    fn write(&self, p: &Path, bytes: impl AsRef<[u8]>) -> PathBuf {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
        p.to_path_buf()
    }

    fn file(&self, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
        self.write(&self.root.join(name), bytes)
    }

    /// Rewrites a JSON file of the dataset through `f`.
    fn edit_json(&self, p: &Path, f: impl FnOnce(&mut serde_json::Value)) {
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(p, serde_json::to_string(&v).unwrap()).unwrap();
    }

    fn validate(&self) -> Vec<String> {
        vec!["validate".into(), s(&self.data)]
    }

    fn score_args(&self, results: &Path) -> Vec<String> {
        vec![
            "score".into(),
            "--dataset".into(),
            s(&self.data),
            "--results".into(),
            s(results),
            "--json".into(),
            s(&self.json),
        ]
    }

    /// `bico score` of one good estimate per frame (so that only the dataset is at fault).
    fn score_good(&self) -> Vec<String> {
        let body = format!(
            "{RESULTS_HEADER}\n{}{}",
            row(1, 0, 1, 0.9, 0.0, "0.1"),
            row(1, 1, 1, 0.9, 0.0, "0.1")
        );
        let r = self.file("good.csv", body);
        self.score_args(&r)
    }

    /// `bico score` of a results file whose body (after the header) is `rows`.
    fn score_rows(&self, name: &str, rows: &str) -> Vec<String> {
        let r = self.file(name, format!("{RESULTS_HEADER}\n{rows}"));
        self.score_args(&r)
    }

    /// `bico generate` of `recipe` into the existing dataset folder (which must stay intact).
    fn generate(&self, name: &str, recipe: &str) -> Vec<String> {
        let r = self.file(name, recipe);
        vec![
            "generate".into(),
            "--recipe".into(),
            s(&r),
            "--out".into(),
            s(&self.data),
            "--backend".into(),
            "raster".into(),
        ]
    }

    /// `bico generate` of a minimal recipe whose one object is the mesh file `name`.
    fn generate_mesh(&self, name: &str, bytes: impl AsRef<[u8]>) -> Vec<String> {
        self.file(name, bytes);
        self.generate(
            "mesh.toml",
            &format!("frames = 1\n[[objects]]\nobject = \"{name}\"\n"),
        )
    }

    /// `bico study` of `recipe` into an existing study folder (which must stay intact).
    fn study(&self, name: &str, recipe: &str) -> Vec<String> {
        let r = self.file(name, recipe);
        let out = self.root.join("study-out");
        self.write(&out.join("results.json"), "{\"earlier\": true}\n");
        vec![
            "study".into(),
            "--recipe".into(),
            s(&r),
            "--out".into(),
            s(&out),
        ]
    }

    /// A training run folder `run/` holding a freshly initialised toy network for object 1.
    fn run_folder(&self) -> PathBuf {
        use bico_estimator::net::{save_checkpoint, BicoNet, BicoNetConfig};
        use bico_estimator::run::{save_manifest, RunManifest};
        use bico_estimator::sample::SampleConfig;
        let dir = self.root.join("run");
        let device = bico_estimator::infer::InferOptions::default().device;
        let net = BicoNetConfig::toy(1);
        save_checkpoint(&dir.join("best.ckpt"), &BicoNet::new(&net, &device), None).unwrap();
        let m = RunManifest {
            sample: SampleConfig::for_net(&net),
            net,
            objects: vec![1],
            dataset: self.data.clone(),
            split_train: "train".into(),
            split_val: "val".into(),
            seed: 1,
            epoch: 1,
            best_epoch: Some(1),
            best_val_adds: Some(0.0),
        };
        save_manifest(&dir, &m).unwrap();
        dir
    }

    /// `bico estimate` with the run folder `run` on the fixture dataset.
    fn estimate(&self, run: &Path) -> Vec<String> {
        vec![
            "estimate".into(),
            "--model".into(),
            s(run),
            "--data".into(),
            s(&self.data),
            "--out".into(),
            s(&self.root.join("est.csv")),
            "--variant".into(),
            "pose-reg".into(),
        ]
    }
}

/// A valid generation recipe of one frame and one built-in object, with `extra` appended.
fn recipe(extra: &str) -> String {
    format!("frames = 1\n[[objects]]\nobject = \"soup_can\"\n{extra}")
}

/// A valid study recipe (the generator recipes of `scenes/`), with `edit` applied to its text.
fn study_recipe(edit: impl FnOnce(String) -> String) -> String {
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let base = format!(
        r#"[study]
name = "cat"
seed = 1
objects = ["soup_can", "mug"]
image = [64, 48]
bootstrap_samples = 10

[train_data]
recipe = "{s}/tabletop.toml"
frames = 4

[occlusion]
recipe = "{s}/occlusion-sweep.toml"
bins = [[0.5, 1.0]]
frames_per_bin = 2

[noise]
recipe = "{s}/noise-sweep.toml"
frames = 2

[[noise.sweeps]]
name = "gauss"
model = {{ model = "gaussian" }}
levels = [0.0, 1.0]

[train]
config = "small"
epochs = 1
crop = 32
batch = 2

[evaluate]
variants = ["pose-reg", "icp"]
overlay_variant = "pose-reg"
"#,
        s = scenes.display()
    );
    edit(base)
}

/// An ASCII PLY of one triangle with `vertices` and `faces` as body lines.
fn ascii_ply(nv: usize, nf: usize, body: &str) -> String {
    format!(
        "ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n\
         property float z\nelement face {nf}\nproperty list uchar int vertex_indices\n\
         end_header\n{body}"
    )
}

const TRI: &str = "0 0 0\n10 0 0\n0 10 0\n3 0 1 2\n";

fn png_rgb(w: u32, h: u32) -> Vec<u8> {
    let mut b = Vec::new();
    RgbImage::new(w, h)
        .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

fn png_gray8(w: u32, h: u32, v: u8) -> Vec<u8> {
    let mut b = Vec::new();
    GrayImage::from_pixel(w, h, Luma([v]))
        .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

fn png_gray16(w: u32, h: u32) -> Vec<u8> {
    let mut b = Vec::new();
    ImageBuffer::<Luma<u16>, Vec<u16>>::new(w, h)
        .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

fn png_rgb16(w: u32, h: u32) -> Vec<u8> {
    let mut b = Vec::new();
    ImageBuffer::<Rgb<u16>, Vec<u16>>::new(w, h)
        .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

/// A glTF JSON of one triangle whose buffer is the file `bin` (36 bytes of positions).
fn gltf_with_bin(bin: &str, byte_length: usize, accessor: usize) -> String {
    format!(
        r#"{{"asset": {{"version": "2.0"}}, "scene": 0, "scenes": [{{"nodes": [0]}}],
 "nodes": [{{"mesh": 0}}],
 "meshes": [{{"primitives": [{{"attributes": {{"POSITION": {accessor}}}}}]}}],
 "buffers": [{{"byteLength": {byte_length}, "uri": "{bin}"}}],
 "bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 36}}],
 "accessors": [{{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
   "min": [0, 0, 0], "max": [1, 1, 0]}}]}}"#
    )
}

fn triangle_bin() -> Vec<u8> {
    [0f32, 0., 0., 1., 0., 0., 0., 1., 0.]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect()
}

type Setup = Box<dyn Fn(&Fixture) -> Vec<String>>;

/// One bad input: its name, what the output must contain, and how to make it.
struct Case {
    name: &'static str,
    want: &'static [&'static str],
    setup: Setup,
}

fn case(
    name: &'static str,
    want: &'static [&'static str],
    setup: impl Fn(&Fixture) -> Vec<String> + 'static,
) -> Case {
    Case {
        name,
        want,
        setup: Box::new(setup),
    }
}

fn cases() -> Vec<Case> {
    let model = |f: &Fixture| f.data.join("models/obj_000001.ply");
    vec![
        // ---- Meshes: the dataset's model PLY (validate and score load it) ----
        case("ply truncated binary", &["obj_000001.ply"], move |f| {
            truncate(&model(f));
            f.validate()
        }),
        case("ply empty file", &["obj_000001.ply"], move |f| {
            f.write(&model(f), "");
            f.validate()
        }),
        case("ply wrong magic", &["obj_000001.ply"], move |f| {
            f.write(&model(f), "solid cube\nfacet normal 0 0 1\n");
            f.validate()
        }),
        case(
            "ply no end_header",
            &["obj_000001.ply", "header"],
            move |f| {
                let t = ascii_ply(3, 1, TRI).replace("end_header\n", "");
                f.write(&model(f), t);
                f.validate()
            },
        ),
        case(
            "ply unknown format",
            &["obj_000001.ply", "format"],
            move |f| {
                let t = ascii_ply(3, 1, TRI).replace("ascii 1.0", "binary_middle_endian 1.0");
                f.write(&model(f), t);
                f.validate()
            },
        ),
        case(
            "ply fewer vertices than the header says",
            &["obj_000001.ply", "vertex"],
            move |f| {
                f.write(&model(f), ascii_ply(5, 1, TRI));
                f.validate()
            },
        ),
        case(
            "ply face index out of range",
            &["obj_000001.ply", "face 0", "vertex 7"],
            move |f| {
                f.write(
                    &model(f),
                    ascii_ply(3, 1, "0 0 0\n10 0 0\n0 10 0\n3 0 1 7\n"),
                );
                f.validate()
            },
        ),
        case(
            "ply unparsable vertex",
            &["obj_000001.ply", "element 'vertex'"],
            move |f| {
                f.write(
                    &model(f),
                    ascii_ply(3, 1, "nan 0 0\n10 0 0\n0 10 0\n3 0 1 2\n"),
                );
                f.validate()
            },
        ),
        case("ply non-numeric vertex", &["obj_000001.ply"], move |f| {
            f.write(
                &model(f),
                ascii_ply(3, 1, "a b c\n10 0 0\n0 10 0\n3 0 1 2\n"),
            );
            f.validate()
        }),
        case("ply without x y z", &["obj_000001.ply", "x"], move |f| {
            let t = ascii_ply(3, 1, TRI).replace("property float x\n", "property float q\n");
            f.write(&model(f), t);
            f.validate()
        }),
        case("ply huge vertex count", &["obj_000001.ply"], move |f| {
            let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n\
                property float x\nproperty float y\nproperty float z\nelement face 1\n\
                property list uchar int vertex_indices\nend_header\n"
                .to_vec();
            b.extend_from_slice(&[0u8; 64]);
            f.write(&model(f), b);
            f.validate()
        }),
        case(
            "ply no faces",
            &["obj_000001.ply", "0 triangles"],
            move |f| {
                f.write(&model(f), ascii_ply(3, 0, "0 0 0\n10 0 0\n0 10 0\n"));
                f.validate()
            },
        ),
        case(
            "ply missing texture",
            &["obj_000001.ply", "tex.png"],
            move |f| {
                let t = ascii_ply(3, 1, TRI).replace(
                    "element vertex",
                    "comment TextureFile tex.png\nelement vertex",
                );
                f.write(&model(f), t);
                f.validate()
            },
        ),
        case(
            "ply truncated, seen by score",
            &["obj_000001.ply"],
            move |f| {
                truncate(&model(f));
                f.score_good()
            },
        ),
        // ---- Meshes: recipe objects (generate loads them) ----
        case("recipe object file missing", &["missing.ply"], |f| {
            f.generate(
                "m.toml",
                "frames = 1\n[[objects]]\nobject = \"missing.ply\"\n",
            )
        }),
        case("recipe object PLY truncated", &["cube.ply"], |f| {
            let p = f.root.join("cube.ply");
            write_cube(&p);
            truncate(&p);
            f.generate("m.toml", "frames = 1\n[[objects]]\nobject = \"cube.ply\"\n")
        }),
        case("obj face index out of range", &["bad.obj"], |f| {
            f.generate_mesh("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
        }),
        case("obj face index zero", &["bad.obj"], |f| {
            f.generate_mesh("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
        }),
        case("obj non-numeric vertex", &["bad.obj"], |f| {
            f.generate_mesh("bad.obj", "v 0 0 0\nv a b c\nv 0 1 0\nf 1 2 3\n")
        }),
        case("obj non-finite vertex", &["bad.obj", "finite"], |f| {
            f.generate_mesh("bad.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
        }),
        case("obj without faces", &["bad.obj"], |f| {
            f.generate_mesh("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n")
        }),
        case("obj empty file", &["bad.obj"], |f| {
            f.generate_mesh("bad.obj", "")
        }),
        case("obj binary garbage", &["bad.obj"], |f| {
            f.generate_mesh("bad.obj", [0xffu8, 0xfe, 0x00, 0x13, 0x37, b'\n', b'f'])
        }),
        case("gltf invalid JSON", &["bad.gltf"], |f| {
            f.generate_mesh("bad.gltf", "{\"asset\": {\"version\": \"2.0\"")
        }),
        case(
            "gltf missing buffer file",
            &["tri.bin", "bad.gltf", "missing"],
            |f| f.generate_mesh("bad.gltf", gltf_with_bin("tri.bin", 36, 0)),
        ),
        case("gltf buffer shorter than declared", &["bad.gltf"], |f| {
            f.file("tri.bin", &triangle_bin()[..20]);
            f.generate_mesh("bad.gltf", gltf_with_bin("tri.bin", 36, 0))
        }),
        case(
            "gltf accessor index out of range",
            &["bad.gltf", "POSITION", "accessor 5"],
            |f| {
                f.file("tri.bin", triangle_bin());
                f.generate_mesh("bad.gltf", gltf_with_bin("tri.bin", 36, 5))
            },
        ),
        case("gltf without meshes", &["bad.gltf"], |f| {
            f.generate_mesh(
                "bad.gltf",
                r#"{"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": []}]}"#,
            )
        }),
        case("glb truncated", &["bad.glb"], |f| {
            f.generate_mesh("bad.glb", b"glTF\x02\x00\x00\x00\xff\x00\x00\x00JSON")
        }),
        case("stl truncated binary", &["bad.stl"], |f| {
            let mut b = vec![0u8; 80];
            b.extend_from_slice(&10u32.to_le_bytes());
            b.extend_from_slice(&[0u8; 60]);
            f.generate_mesh("bad.stl", b)
        }),
        case(
            "mesh unknown extension",
            &["cube.fbx", "nor a mesh file"],
            |f| f.generate_mesh("cube.fbx", "whatever"),
        ),
        // ---- Images ----
        case("rgb wrong size", &["rgb/000000.png", "20x12"], |f| {
            f.write(&f.scene("rgb/000000.png"), png_rgb(20, 12));
            f.validate()
        }),
        case("rgb truncated", &["rgb/000000.png"], |f| {
            truncate(&f.scene("rgb/000000.png"));
            f.validate()
        }),
        case("rgb 16-bit", &["rgb/000000.png", "8 bits"], |f| {
            f.write(&f.scene("rgb/000000.png"), png_rgb16(16, 12));
            f.validate()
        }),
        case("rgb missing", &["rgb/000000.png", "missing"], |f| {
            std::fs::remove_file(f.scene("rgb/000000.png")).unwrap();
            f.validate()
        }),
        case("depth wrong size", &["depth/000000.png", "15x12"], |f| {
            f.write(&f.scene("depth/000000.png"), png_gray16(15, 12));
            f.validate()
        }),
        case("depth truncated", &["depth/000001.png", "decode"], |f| {
            truncate(&f.scene("depth/000001.png"));
            f.validate()
        }),
        case("depth 8-bit", &["depth/000000.png", "16-bit"], |f| {
            f.write(&f.scene("depth/000000.png"), png_gray8(16, 12, 3));
            f.validate()
        }),
        case("depth not a PNG", &["depth/000000.png"], |f| {
            f.write(&f.scene("depth/000000.png"), "not an image\n");
            f.validate()
        }),
        case("depth missing", &["depth/000000.png", "missing"], |f| {
            std::fs::remove_file(f.scene("depth/000000.png")).unwrap();
            f.validate()
        }),
        case("mask wrong size", &["mask/000000_000000.png"], |f| {
            f.write(&f.scene("mask/000000_000000.png"), png_gray8(5, 5, 0));
            f.validate()
        }),
        case("mask truncated", &["mask_visib/000001_000000.png"], |f| {
            truncate(&f.scene("mask_visib/000001_000000.png"));
            f.validate()
        }),
        case(
            "mask missing",
            &["mask_visib/000000_000000.png", "missing"],
            |f| {
                std::fs::remove_file(f.scene("mask_visib/000000_000000.png")).unwrap();
                f.validate()
            },
        ),
        case(
            "depth truncated, seen by evaluate",
            &["depth/000000.png"],
            |f| {
                truncate(&f.scene("depth/000000.png"));
                vec![
                    "evaluate".into(),
                    "--data".into(),
                    s(&f.data),
                    "--variant".into(),
                    "icp".into(),
                ]
            },
        ),
        // ---- BOP JSON ----
        case("scene_gt syntax error", &["scene_gt.json", "line"], |f| {
            f.write(&f.scene("scene_gt.json"), "{\"0\": [{\"obj_id\": 1,}]}");
            f.validate()
        }),
        case(
            "scene_gt R of 8 numbers",
            &["scene_gt.json", "`0[0]`", "invalid length 8"],
            |f| {
                f.edit_json(&f.scene("scene_gt.json"), |v| {
                    v["0"][0]["cam_R_m2c"] = serde_json::json!([1, 0, 0, 0, 1, 0, 0, 0]);
                });
                f.validate()
            },
        ),
        case(
            "scene_gt R not a rotation",
            &["scene_gt.json", "`1[0].cam_R_m2c`", "not orthonormal"],
            |f| {
                f.edit_json(&f.scene("scene_gt.json"), |v| {
                    v["1"][0]["cam_R_m2c"] = serde_json::json!([2, 0, 0, 0, 2, 0, 0, 0, 2]);
                });
                f.validate()
            },
        ),
        case("scene_gt t null", &["scene_gt.json", "cam_t_m2c"], |f| {
            f.edit_json(&f.scene("scene_gt.json"), |v| {
                v["0"][0]["cam_t_m2c"] = serde_json::json!([0, null, 1000]);
            });
            f.validate()
        }),
        case(
            "scene_gt key not an image id",
            &["scene_gt.json", "abc"],
            |f| {
                f.edit_json(&f.scene("scene_gt.json"), |v| {
                    let x = v["0"].clone();
                    v["abc"] = x;
                });
                f.validate()
            },
        ),
        case(
            "scene_gt obj_id not a model",
            &["scene_gt.json", "obj_id", "9"],
            |f| {
                f.edit_json(&f.scene("scene_gt.json"), |v| {
                    v["0"][0]["obj_id"] = serde_json::json!(9);
                });
                f.validate()
            },
        ),
        case(
            "scene_gt obj_id missing",
            &["scene_gt.json", "obj_id"],
            |f| {
                f.edit_json(&f.scene("scene_gt.json"), |v| {
                    v["0"][0].as_object_mut().unwrap().remove("obj_id");
                });
                f.validate()
            },
        ),
        case(
            "scene_gt missing, seen by score",
            &["good.csv", "no ground truth"],
            |f| {
                std::fs::remove_file(f.scene("scene_gt.json")).unwrap();
                f.score_good()
            },
        ),
        case(
            "scene_camera cam_K missing",
            &["scene_camera.json", "cam_K"],
            |f| {
                f.edit_json(&f.scene("scene_camera.json"), |v| {
                    v["0"].as_object_mut().unwrap().remove("cam_K");
                });
                f.validate()
            },
        ),
        case(
            "scene_camera cam_K of 8 numbers",
            &["scene_camera.json", "`0`", "invalid length 8"],
            |f| {
                f.edit_json(&f.scene("scene_camera.json"), |v| {
                    v["0"]["cam_K"] = serde_json::json!([40, 0, 7.5, 0, 40, 5.5, 0, 0]);
                });
                f.validate()
            },
        ),
        case(
            "scene_camera depth_scale negative",
            &["scene_camera.json", "depth_scale"],
            |f| {
                f.edit_json(&f.scene("scene_camera.json"), |v| {
                    v["1"]["depth_scale"] = serde_json::json!(-1.0);
                });
                f.validate()
            },
        ),
        case(
            "scene_camera zero focal, seen by evaluate",
            &["scene_camera.json", "cam_K"],
            |f| {
                f.edit_json(&f.scene("scene_camera.json"), |v| {
                    v["0"]["cam_K"] = serde_json::json!([0, 0, 0, 0, 0, 0, 0, 0, 0]);
                });
                vec![
                    "evaluate".into(),
                    "--data".into(),
                    s(&f.data),
                    "--variant".into(),
                    "icp".into(),
                ]
            },
        ),
        case(
            "scene_gt_info visib_fract above 1",
            &["scene_gt_info.json", "visib_fract"],
            |f| {
                f.edit_json(&f.scene("scene_gt_info.json"), |v| {
                    v["0"][0]["visib_fract"] = serde_json::json!(1.5);
                });
                f.validate()
            },
        ),
        case(
            "scene_gt_info negative bbox",
            &["scene_gt_info.json", "bbox_obj"],
            |f| {
                f.edit_json(&f.scene("scene_gt_info.json"), |v| {
                    v["0"][0]["bbox_obj"] = serde_json::json!([7, 5, -1, 1]);
                });
                f.validate()
            },
        ),
        case(
            "scene_gt_info count differs",
            &["scene_gt_info.json", "entries"],
            |f| {
                f.edit_json(&f.scene("scene_gt_info.json"), |v| {
                    let x = v["0"][0].clone();
                    v["0"].as_array_mut().unwrap().push(x);
                });
                f.validate()
            },
        ),
        case(
            "models_info syntax error",
            &["models_info.json", "line"],
            |f| {
                f.write(
                    &f.data.join("models/models_info.json"),
                    "{\"1\": {\"diameter\": }",
                );
                f.validate()
            },
        ),
        case(
            "models_info negative diameter",
            &["models_info.json", "1.diameter"],
            |f| {
                f.edit_json(&f.data.join("models/models_info.json"), |v| {
                    v["1"]["diameter"] = serde_json::json!(-5.0);
                });
                f.score_good()
            },
        ),
        case(
            "models_info key not an obj_id",
            &["models_info.json", "one"],
            |f| {
                f.edit_json(&f.data.join("models/models_info.json"), |v| {
                    let x = v["1"].clone();
                    v["one"] = x;
                });
                f.validate()
            },
        ),
        case(
            "models_info missing, seen by score",
            &["models_info.json"],
            |f| {
                std::fs::remove_file(f.data.join("models/models_info.json")).unwrap();
                f.score_good()
            },
        ),
        case(
            "models_info discrete symmetry of 15 numbers",
            &["models_info.json", "symmetries_discrete[0]", "16"],
            |f| {
                f.edit_json(&f.data.join("models/models_info.json"), |v| {
                    let m = vec![1; 15];
                    v["1"]["symmetries_discrete"] = serde_json::json!([m]);
                });
                f.score_good()
            },
        ),
        case(
            "models_info continuous symmetry of zero axis",
            &["models_info.json", "symmetries_continuous[0]", "axis"],
            |f| {
                f.edit_json(&f.data.join("models/models_info.json"), |v| {
                    v["1"]["symmetries_continuous"] =
                        serde_json::json!([{"axis": [0, 0, 0], "offset": [0, 0, 0]}]);
                });
                f.score_good()
            },
        ),
        case(
            "study missing generator recipe",
            &["s_base.toml", "nowhere.toml"],
            |f| {
                f.study(
                    "s_base.toml",
                    &study_recipe(|t| t.replace("tabletop.toml", "nowhere.toml")),
                )
            },
        ),
        case("camera.json fx missing", &["camera.json", "fx"], |f| {
            f.edit_json(&f.data.join("camera.json"), |v| {
                v.as_object_mut().unwrap().remove("fx");
            });
            f.validate()
        }),
        case("camera.json width zero", &["camera.json", "width"], |f| {
            f.edit_json(&f.data.join("camera.json"), |v| {
                v["width"] = serde_json::json!(0);
            });
            f.validate()
        }),
        case(
            "camera.json depth_scale negative",
            &["camera.json", "depth_scale"],
            |f| {
                f.edit_json(&f.data.join("camera.json"), |v| {
                    v["depth_scale"] = serde_json::json!(-0.1);
                });
                f.validate()
            },
        ),
        case("camera.json not JSON", &["camera.json"], |f| {
            f.write(&f.data.join("camera.json"), [0xffu8, 0x00, 0x7b]);
            f.validate()
        }),
        case(
            "dataset path is a regular file",
            &["plain.txt", "not a directory"],
            |f| {
                let p = f.file("plain.txt", "x\n");
                vec!["validate".into(), s(&p)]
            },
        ),
        // ---- Results CSVs ----
        case("results wrong header", &["bad_header.csv", "header"], |f| {
            let r = f.file(
                "bad_header.csv",
                format!("a,b,c\n{}", row(1, 0, 1, 0.9, 0.0, "0.1")),
            );
            f.score_args(&r)
        }),
        case(
            "results R of 8 numbers",
            &["r8.csv", "line 2", "`R`", "9 numbers"],
            |f| f.score_rows("r8.csv", "1,0,1,0.9,1 0 0 0 1 0 0 0,0 0 1000,0.1\n"),
        ),
        case(
            "results R not a rotation",
            &["rrot.csv", "line 2", "`R`", "not a rotation"],
            |f| f.score_rows("rrot.csv", "1,0,1,0.9,2 0 0 0 2 0 0 0 2,0 0 1000,0.1\n"),
        ),
        case(
            "results t not numeric",
            &["tnum.csv", "line 2", "`t`", "3 numbers"],
            |f| f.score_rows("tnum.csv", "1,0,1,0.9,1 0 0 0 1 0 0 0 1,0 x 1000,0.1\n"),
        ),
        case(
            "results t infinite",
            &["tinf.csv", "line 2", "`t`", "non-finite"],
            |f| f.score_rows("tinf.csv", "1,0,1,0.9,1 0 0 0 1 0 0 0 1,0 inf 1000,0.1\n"),
        ),
        case(
            "results score NaN",
            &["snan.csv", "line 2", "`score`", "not finite"],
            |f| f.score_rows("snan.csv", "1,0,1,NaN,1 0 0 0 1 0 0 0 1,0 0 1000,0.1\n"),
        ),
        case(
            "results too few columns",
            &["cols.csv", "line 2", "7 columns"],
            |f| f.score_rows("cols.csv", "1,0,1,0.9,1 0 0 0 1 0 0 0 1\n"),
        ),
        case(
            "results negative scene_id",
            &["negscene.csv", "line 2", "`scene_id`", "not an integer"],
            |f| {
                f.score_rows(
                    "negscene.csv",
                    "-1,0,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1000,0.1\n",
                )
            },
        ),
        case(
            "results time not numeric",
            &["tword.csv", "line 2", "`time`", "not a number"],
            |f| f.score_rows("tword.csv", "1,0,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1000,soon\n"),
        ),
        case("results not UTF-8", &["bin.csv"], |f| {
            let r = f.file("bin.csv", [0xffu8, 0xfe, 0x00, 0x01, b'\n', 0x80]);
            f.score_args(&r)
        }),
        case("results missing", &["nowhere.csv"], |f| {
            f.score_args(&f.root.join("nowhere.csv"))
        }),
        case(
            "results obj_id not in the models",
            &["unknown_obj.csv", "line 2", "obj_id 5"],
            |f| f.score_rows("unknown_obj.csv", &row(1, 0, 5, 0.9, 0.0, "0.1")),
        ),
        // ---- Generation recipes ----
        case("recipe TOML syntax error", &["syntax.toml", "line"], |f| {
            f.generate("syntax.toml", "frames = = 1\n")
        }),
        case("recipe unknown key", &["unknown.toml", "framez"], |f| {
            f.generate("unknown.toml", &recipe("framez = 3\n"))
        }),
        case("recipe zero frames", &["zero.toml", "frames"], |f| {
            f.generate(
                "zero.toml",
                "frames = 0\n[[objects]]\nobject = \"soup_can\"\n",
            )
        }),
        case(
            "recipe negative focal length",
            &["focal.toml", "`camera`", "focal lengths"],
            |f| {
                f.generate(
                "focal.toml",
                &recipe("[camera]\ncam_K = [-40.0, 0.0, 7.5, 0.0, 40.0, 5.5, 0.0, 0.0, 1.0]\nwidth = 16\nheight = 12\n"),
            )
            },
        ),
        case("recipe zero width", &["width.toml", "width"], |f| {
            f.generate(
                "width.toml",
                &recipe("[camera]\ncam_K = [40.0, 0.0, 7.5, 0.0, 40.0, 5.5, 0.0, 0.0, 1.0]\nwidth = 0\nheight = 12\n"),
            )
        }),
        case(
            "recipe unknown built-in object",
            &["obj.toml", "no_such_thing"],
            |f| {
                f.generate(
                    "obj.toml",
                    "frames = 1\n[[objects]]\nobject = \"no_such_thing\"\n",
                )
            },
        ),
        case("recipe no objects", &["none.toml", "objects"], |f| {
            f.generate("none.toml", "frames = 1\n")
        }),
        case(
            "recipe instances min above max",
            &["inst.toml", "instances"],
            |f| f.generate("inst.toml", &recipe("[compose]\ninstances = [3, 1]\n")),
        ),
        case(
            "recipe negative noise level",
            &["level.toml", "sensor.depth[0].level"],
            |f| {
                f.generate(
                    "level.toml",
                    &recipe("[[sensor.depth]]\nmodel = \"kinect_v1\"\nlevel = -1.0\n"),
                )
            },
        ),
        case(
            "recipe probability above 1",
            &["prob.toml", "sensor.depth[0].centre_probability"],
            |f| {
                f.generate(
                    "prob.toml",
                    &recipe(
                        "[[sensor.depth]]\nmodel = \"random_holes\"\ncentre_probability = 1.5\n",
                    ),
                )
            },
        ),
        case(
            "recipe unknown noise model",
            &["model.toml", "line 5", "kinect_v9"],
            |f| {
                f.generate(
                    "model.toml",
                    &recipe("[[sensor.depth]]\nmodel = \"kinect_v9\"\n"),
                )
            },
        ),
        case("recipe empty occlusion bins", &["bins.toml", "bins"], |f| {
            f.generate("bins.toml", &recipe("[compose.occlusion]\nbins = []\n"))
        }),
        case(
            "recipe jpeg quality above 100",
            &["jpeg.toml", "jpeg_quality"],
            |f| {
                f.generate(
                    "jpeg.toml",
                    &recipe("[images]\nrgb = \"jpg\"\njpeg_quality = 101\n"),
                )
            },
        ),
        case(
            "recipe zero depth_scale",
            &["dscale.toml", "depth_scale"],
            |f| f.generate("dscale.toml", &recipe("[images]\ndepth_scale = 0.0\n")),
        ),
        case(
            "recipe negative object scale",
            &["scale.toml", "scale"],
            |f| {
                f.generate(
                    "scale.toml",
                    "frames = 1\n[[objects]]\nobject = \"soup_can\"\nscale = -1.0\n",
                )
            },
        ),
        case("recipe not UTF-8", &["latin1.toml"], |f| {
            let r = f.file("latin1.toml", b"name = \"caf\xe9\"\nframes = 1\n");
            vec![
                "generate".into(),
                "--recipe".into(),
                s(&r),
                "--out".into(),
                s(&f.data),
            ]
        }),
        // ---- Study recipes ----
        case("study TOML syntax error", &["s_syntax.toml", "line"], |f| {
            f.study(
                "s_syntax.toml",
                &study_recipe(|t| t.replace("seed = 1", "seed = = 1")),
            )
        }),
        case(
            "study unknown key",
            &["s_key.toml", "bootstrap_sample"],
            |f| {
                f.study(
                    "s_key.toml",
                    &study_recipe(|t| t.replace("bootstrap_samples", "bootstrap_sample")),
                )
            },
        ),
        case(
            "study empty occlusion bins",
            &["s_bins.toml", "occlusion.bins"],
            |f| {
                f.study(
                    "s_bins.toml",
                    &study_recipe(|t| t.replace("bins = [[0.5, 1.0]]", "bins = []")),
                )
            },
        ),
        case(
            "study bin above 1",
            &["s_bin.toml", "occlusion.bins[0]"],
            |f| {
                f.study(
                    "s_bin.toml",
                    &study_recipe(|t| t.replace("bins = [[0.5, 1.0]]", "bins = [[0.5, 1.5]]")),
                )
            },
        ),
        case(
            "study zero bootstrap samples",
            &["s_boot.toml", "bootstrap_samples"],
            |f| {
                f.study(
                    "s_boot.toml",
                    &study_recipe(|t| t.replace("bootstrap_samples = 10", "bootstrap_samples = 0")),
                )
            },
        ),
        case(
            "study typo in an inline noise model",
            &["s_typo.toml", "line 23", "unknown field `sigma`"],
            |f| {
                f.study(
                    "s_typo.toml",
                    &study_recipe(|t| {
                        t.replace(
                            "{ model = \"gaussian\" }",
                            "{ model = \"gaussian\", sigma = 1.0 }",
                        )
                    }),
                )
            },
        ),
        case(
            "study NaN in an inline noise model",
            &["s_nan.toml", "noise.sweeps[0].model.sigma_m"],
            |f| {
                f.study(
                    "s_nan.toml",
                    &study_recipe(|t| {
                        t.replace(
                            "{ model = \"gaussian\" }",
                            "{ model = \"gaussian\", sigma_m = nan }",
                        )
                    }),
                )
            },
        ),
        case(
            "study negative noise level",
            &["s_level.toml", "noise.sweeps[0].levels"],
            |f| {
                f.study(
                    "s_level.toml",
                    &study_recipe(|t| t.replace("levels = [0.0, 1.0]", "levels = [0.0, -1.0]")),
                )
            },
        ),
        case(
            "study unknown object",
            &["s_obj.toml", "no_such_thing"],
            |f| {
                f.study(
                    "s_obj.toml",
                    &study_recipe(|t| t.replace("\"mug\"", "\"no_such_thing\"")),
                )
            },
        ),
        case("study unknown variant", &["s_var.toml", "fancy"], |f| {
            f.study(
                "s_var.toml",
                &study_recipe(|t| {
                    t.replace("[\"pose-reg\", \"icp\"]", "[\"pose-reg\", \"fancy\"]")
                }),
            )
        }),
        case(
            "study zero epochs",
            &["s_epochs.toml", "train.epochs"],
            |f| {
                f.study(
                    "s_epochs.toml",
                    &study_recipe(|t| t.replace("epochs = 1", "epochs = 0")),
                )
            },
        ),
        // ---- Checkpoints and run folders ----
        case("checkpoint bad magic", &["best.ckpt", "magic"], |f| {
            let run = f.run_folder();
            let p = run.join("best.ckpt");
            let mut b = std::fs::read(&p).unwrap();
            b[..4].copy_from_slice(b"XXXX");
            f.write(&p, b);
            f.estimate(&run)
        }),
        case("checkpoint truncated", &["best.ckpt", "truncated"], |f| {
            let run = f.run_folder();
            truncate(&run.join("best.ckpt"));
            f.estimate(&run)
        }),
        case(
            "checkpoint finite weight corrupted",
            &["best.ckpt", "model record"],
            |f| {
                let run = f.run_folder();
                let p = run.join("best.ckpt");
                let mut b = std::fs::read(&p).unwrap();
                let at = b.len() - 32 - 8 - 64; // inside the record, before the trailer
                b[at] ^= 0x01;
                f.write(&p, b);
                f.estimate(&run)
            },
        ),
        case(
            "checkpoint trailing bytes",
            &["best.ckpt", "after the sections"],
            |f| {
                let run = f.run_folder();
                let p = run.join("best.ckpt");
                let mut b = std::fs::read(&p).unwrap();
                b.extend_from_slice(b"junk");
                f.write(&p, b);
                f.estimate(&run)
            },
        ),
        case("checkpoint missing", &["best.ckpt"], |f| {
            let run = f.run_folder();
            std::fs::remove_file(run.join("best.ckpt")).unwrap();
            f.estimate(&run)
        }),
        case(
            "checkpoint of another network",
            &["best.ckpt", "config"],
            |f| {
                use bico_estimator::net::{save_checkpoint, BicoNet, BicoNetConfig};
                let run = f.run_folder();
                let device = bico_estimator::infer::InferOptions::default().device;
                let mut other = BicoNetConfig::toy(1);
                other.n_points += 8;
                save_checkpoint(&run.join("best.ckpt"), &BicoNet::new(&other, &device), None)
                    .unwrap();
                f.estimate(&run)
            },
        ),
        case("run.json malformed", &["run.json", "line"], |f| {
            let run = f.run_folder();
            f.write(&run.join("run.json"), "{\"net\": ");
            f.estimate(&run)
        }),
        case(
            "run.json objects and classes differ",
            &["run.json", "objects"],
            |f| {
                let run = f.run_folder();
                f.edit_json(&run.join("run.json"), |v| {
                    v["objects"] = serde_json::json!([1, 2]);
                });
                f.estimate(&run)
            },
        ),
        case("run folder missing", &["no_run", "run.json"], |f| {
            f.estimate(&f.root.join("no_run"))
        }),
    ]
}

fn assert_all_refused(cases: &[Case]) {
    let failures = run_cases(cases);
    eprintln!("{} bad inputs tried", cases.len());
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

#[test]
fn catalogue_of_bad_inputs() {
    let cases = cases();
    assert!(cases.len() >= 60, "only {} cases", cases.len());
    assert_all_refused(&cases);
}

/// Runs every case on a fresh fixture; returns one text per failed case.
fn run_cases(cases: &[Case]) -> Vec<String> {
    let mut names = std::collections::BTreeSet::new();
    let mut failures = Vec::new();
    for c in cases {
        assert!(names.insert(c.name), "duplicate case name {:?}", c.name);
        let f = fixture();
        let args = (c.setup)(&f);
        let before = tree(&f.root);
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = bico(&argv);
        let t = text(&o);
        let mut wrong = Vec::new();
        if o.status.code() == Some(0) {
            wrong.push("exit 0".to_string());
        }
        if o.status.code() == Some(101) || t.contains("panicked") {
            wrong.push("panic".to_string());
        }
        if o.status.code().is_none() {
            wrong.push(format!("killed: {}", o.status));
        }
        for w in c.want {
            if !t.contains(w) {
                wrong.push(format!("no {w:?}"));
            }
        }
        let after = tree(&f.root);
        if after != before {
            let changed: Vec<_> = before
                .keys()
                .chain(after.keys())
                .collect::<std::collections::BTreeSet<_>>()
                .into_iter()
                .filter(|k| before.get(*k) != after.get(*k))
                .map(|k| k.strip_prefix(&f.root).unwrap().display().to_string())
                .collect();
            wrong.push(format!("changed {changed:?}"));
        }
        if !wrong.is_empty() {
            failures.push(format!(
                "{}: {} (exit {:?})\n    {}",
                c.name,
                wrong.join(", "),
                o.status.code(),
                t.trim().replace('\n', "\n    ")
            ));
        }
    }
    failures
}
