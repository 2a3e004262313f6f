#include "render/offscreen_renderer.h"

// GL entry points: Debian 12's libOSMesa (Mesa 22.3) exports the whole GL API itself
// (glCreateShader, glGenFramebuffers, ... are dynamic symbols of libOSMesa.so.8), so we
// link against it directly with the prototypes of GL/glext.h; no libGL, no loader.
#define GL_GLEXT_PROTOTYPES 1
#include <GL/osmesa.h>
#include <GL/glext.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>

namespace softservo::render {
namespace {

// Vertex shader: world -> camera -> clip. v_pcam is the camera-frame position; its
// z, interpolated perspective-correctly, is the exact z of the surface at the pixel.
constexpr const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_position;  // world [m]
layout(location = 1) in vec3 a_color;     // albedo RGB
uniform mat4 u_cam_from_world;
uniform mat4 u_clip_from_cam;
uniform float u_depth_bias;  // [m] toward the camera along the ray, for the depth test only
out vec3 v_pcam;
out vec3 v_color;
void main() {
  vec4 p = u_cam_from_world * vec4(a_position, 1.0);
  v_pcam = p.xyz;
  v_color = a_color;
  // a point moved along its own ray projects to the same pixel: only visibility changes
  float r = length(p.xyz);
  vec3 q = r > 0.0 ? p.xyz * max(0.0, 1.0 - u_depth_bias / r) : p.xyz;
  gl_Position = u_clip_from_cam * vec4(q, 1.0);
}
)";

// Fragment shader: flat normal from the screen-space derivatives of the camera-frame
// position (exact on a planar triangle, helper pixels extrapolate on its plane),
// |cos| of its angle to the viewing ray (the camera is at the origin), Lambert with
// the light at the camera. Attachment 0 holds the colour and |cos| (8-bit alpha: the
// grazing-angle threshold is then known to 0.25 deg at 75 deg), attachment 1 the
// camera z as a 32-bit float.
constexpr const char* kFragmentShader = R"(#version 330 core
in vec3 v_pcam;
in vec3 v_color;
uniform float u_ambient;
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_depth;
void main() {
  vec3 n = cross(dFdx(v_pcam), dFdy(v_pcam));
  float n_len = length(n);
  float r_len = length(v_pcam);
  float c = (n_len > 0.0 && r_len > 0.0) ? clamp(abs(dot(n, v_pcam)) / (n_len * r_len), 0.0, 1.0) : 0.0;
  o_color = vec4(v_color * (u_ambient + (1.0 - u_ambient) * c), c);
  o_depth = v_pcam.z;
}
)";

GLuint CompileShader(GLenum type, const char* source) {
  const GLuint shader = glCreateShader(type);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[4096] = {0};
    glGetShaderInfoLog(shader, sizeof(log) - 1, nullptr, log);
    glDeleteShader(shader);
    throw RenderError(std::string("OffscreenRenderer: ") + (type == GL_VERTEX_SHADER ? "vertex" : "fragment") +
                      " shader does not compile: " + log);
  }
  return shader;
}

std::string GlString(GLenum name) {
  const GLubyte* s = glGetString(name);
  return s ? reinterpret_cast<const char*>(s) : "?";
}

}  // namespace

struct OffscreenRenderer::Impl {
  // one mesh as uploaded: where it lives in the GL buffers and what was uploaded
  struct MeshSlot {
    int vertex_offset = 0;   // first vertex in the position/colour buffers
    int num_vertices = 0;
    int index_offset = 0;    // first index (not triangle) in the index buffer
    int num_triangles = 0;
    bool uploaded = false;   // triangles/colors below are what the GL buffers hold
    std::vector<std::array<int32_t, 3>> triangles;
    Eigen::Matrix3Xf colors;
  };

  OSMesaContext context = nullptr;
  std::vector<uint8_t> default_buffer;  // OSMesa's (unused) default framebuffer, 4x4 RGBA
  GLuint fbo = 0, rb_color = 0, rb_z = 0, rb_depth = 0;
  GLuint program = 0, vao = 0, vbo_position = 0, vbo_color = 0, ebo = 0;
  GLint u_cam_from_world = -1, u_clip_from_cam = -1, u_ambient = -1, u_depth_bias = -1;
  size_t vertex_capacity = 0, index_capacity = 0;  // in vertices / indices
  std::vector<MeshSlot> slots;

  std::vector<uint8_t> rgba;     // readback (4 x width x height)
  std::string description;

  void MakeCurrent() {
    if (OSMesaGetCurrentContext() == context) return;
    if (!OSMesaMakeCurrent(context, default_buffer.data(), GL_UNSIGNED_BYTE, 4, 4))
      throw RenderError("OffscreenRenderer: OSMesaMakeCurrent failed");
  }
};

Eigen::Matrix4f OffscreenRenderer::ClipFromCamera(const CameraIntrinsics& k) {
  const double w = k.width, h = k.height, n = k.z_near, f = k.z_far;
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 0) = 2 * k.fx / w;
  m(0, 2) = (2 * k.cx + 1 - w) / w;
  m(1, 1) = 2 * k.fy / h;
  m(1, 2) = (2 * k.cy + 1 - h) / h;
  m(2, 2) = (f + n) / (f - n);
  m(2, 3) = -2 * f * n / (f - n);
  m(3, 2) = 1;
  return m.cast<float>();
}

OffscreenRenderer::OffscreenRenderer(const CameraIntrinsics& intrinsics, RenderOptions options)
    : impl_(std::make_unique<Impl>()), intrinsics_(intrinsics) {
  const CameraIntrinsics& k = intrinsics;
  if (k.width <= 0 || k.height <= 0 || k.width > 8192 || k.height > 8192) {
    std::ostringstream os;
    os << "OffscreenRenderer: image size: expected 1..8192 x 1..8192 pixels, got " << k.width << " x " << k.height;
    throw RenderError(os.str());
  }
  if (!(k.fx > 0) || !(k.fy > 0) || !std::isfinite(k.cx) || !std::isfinite(k.cy)) {
    std::ostringstream os;
    os << "OffscreenRenderer: intrinsics: expected fx, fy > 0 and finite cx, cy, got fx=" << k.fx << " fy=" << k.fy
       << " cx=" << k.cx << " cy=" << k.cy;
    throw RenderError(os.str());
  }
  if (!(k.z_near > 0) || !(k.z_far > k.z_near) || !std::isfinite(k.z_far)) {
    std::ostringstream os;
    os << "OffscreenRenderer: clipping range: expected 0 < z_near < z_far [m], got z_near=" << k.z_near
       << " z_far=" << k.z_far;
    throw RenderError(os.str());
  }
  if (!(options.ambient >= 0 && options.ambient <= 1)) {
    std::ostringstream os;
    os << "OffscreenRenderer: ambient: expected in [0, 1], got " << options.ambient;
    throw RenderError(os.str());
  }

  Impl& g = *impl_;
  const int attributes[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0, OSMESA_STENCIL_BITS, 0,
                            OSMESA_ACCUM_BITS, 0, OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                            OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
  g.context = OSMesaCreateContextAttribs(attributes, nullptr);
  if (!g.context)
    throw RenderError(
        "OffscreenRenderer: OSMesaCreateContextAttribs could not create an OpenGL 3.3 core-profile context "
        "(needs Mesa's OSMesa with llvmpipe, Debian package libosmesa6)");
  g.default_buffer.assign(4 * 4 * 4, 0);
  g.MakeCurrent();
  g.description = "OpenGL " + GlString(GL_VERSION) + ", " + GlString(GL_RENDERER);

  // framebuffer: RGBA8 (colour, |cos|), R32F z, 32-bit float depth for visibility
  const int w = k.width, h = k.height;
  glGenFramebuffers(1, &g.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, g.fbo);
  glGenRenderbuffers(1, &g.rb_color);
  glBindRenderbuffer(GL_RENDERBUFFER, g.rb_color);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, w, h);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, g.rb_color);
  glGenRenderbuffers(1, &g.rb_z);
  glBindRenderbuffer(GL_RENDERBUFFER, g.rb_z);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_R32F, w, h);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT1, GL_RENDERBUFFER, g.rb_z);
  glGenRenderbuffers(1, &g.rb_depth);
  glBindRenderbuffer(GL_RENDERBUFFER, g.rb_depth);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT32F, w, h);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, g.rb_depth);
  const GLenum status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
  if (status != GL_FRAMEBUFFER_COMPLETE) {
    std::ostringstream os;
    os << "OffscreenRenderer: framebuffer (RGBA8 + R32F + DEPTH32F, " << w << " x " << h
       << ") incomplete, status 0x" << std::hex << status;
    throw RenderError(os.str());
  }
  const GLenum draw_buffers[] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
  glDrawBuffers(2, draw_buffers);

  // program
  const GLuint vs = CompileShader(GL_VERTEX_SHADER, kVertexShader);
  const GLuint fs = CompileShader(GL_FRAGMENT_SHADER, kFragmentShader);
  g.program = glCreateProgram();
  glAttachShader(g.program, vs);
  glAttachShader(g.program, fs);
  glLinkProgram(g.program);
  glDeleteShader(vs);
  glDeleteShader(fs);
  GLint linked = 0;
  glGetProgramiv(g.program, GL_LINK_STATUS, &linked);
  if (!linked) {
    char log[4096] = {0};
    glGetProgramInfoLog(g.program, sizeof(log) - 1, nullptr, log);
    throw RenderError(std::string("OffscreenRenderer: shader program does not link: ") + log);
  }
  g.u_cam_from_world = glGetUniformLocation(g.program, "u_cam_from_world");
  g.u_clip_from_cam = glGetUniformLocation(g.program, "u_clip_from_cam");
  g.u_ambient = glGetUniformLocation(g.program, "u_ambient");
  g.u_depth_bias = glGetUniformLocation(g.program, "u_depth_bias");
  glUseProgram(g.program);
  const Eigen::Matrix4f clip = ClipFromCamera(k);
  glUniformMatrix4fv(g.u_clip_from_cam, 1, GL_FALSE, clip.data());
  glUniform1f(g.u_ambient, options.ambient);

  // vertex arrays (buffers allocated on the first scene)
  glGenVertexArrays(1, &g.vao);
  glBindVertexArray(g.vao);
  glGenBuffers(1, &g.vbo_position);
  glGenBuffers(1, &g.vbo_color);
  glGenBuffers(1, &g.ebo);
  glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, g.ebo);

  glViewport(0, 0, w, h);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  glDisable(GL_CULL_FACE);
  glDisable(GL_DITHER);
  glDisable(GL_BLEND);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);

  const size_t num_pixels = static_cast<size_t>(w) * h;
  g.rgba.resize(4 * num_pixels);
  view_cosine_.assign(num_pixels, 0.0f);
  if (glGetError() != GL_NO_ERROR) throw RenderError("OffscreenRenderer: OpenGL error while setting up the context");
}

OffscreenRenderer::~OffscreenRenderer() {
  Impl& g = *impl_;
  if (!g.context) return;
  if (OSMesaMakeCurrent(g.context, g.default_buffer.data(), GL_UNSIGNED_BYTE, 4, 4)) {
    glDeleteBuffers(1, &g.vbo_position);
    glDeleteBuffers(1, &g.vbo_color);
    glDeleteBuffers(1, &g.ebo);
    glDeleteVertexArrays(1, &g.vao);
    glDeleteProgram(g.program);
    glDeleteRenderbuffers(1, &g.rb_color);
    glDeleteRenderbuffers(1, &g.rb_z);
    glDeleteRenderbuffers(1, &g.rb_depth);
    glDeleteFramebuffers(1, &g.fbo);
  }
  OSMesaDestroyContext(g.context);
}

std::string OffscreenRenderer::Describe() const { return impl_->description; }

void OffscreenRenderer::Render(const Scene& scene, const Eigen::Isometry3d& T_world_cam, RgbdFrame& frame) {
  Impl& g = *impl_;
  g.MakeCurrent();

  // layout: offsets of every mesh; buffers regrown only when the scene outgrows them
  const size_t num_meshes = scene.meshes.size();
  bool relayout = g.slots.size() != num_meshes;
  if (!relayout) {
    for (size_t i = 0; i < num_meshes; ++i) {
      const SceneMesh& m = scene.meshes[i];
      if (g.slots[i].num_vertices != m.vertices.cols() ||
          g.slots[i].num_triangles != static_cast<int>(m.triangles.size())) {
        relayout = true;
        break;
      }
    }
  }
  if (relayout) {
    g.slots.resize(num_meshes);
    size_t num_vertices = 0, num_indices = 0;
    for (size_t i = 0; i < num_meshes; ++i) {
      const SceneMesh& m = scene.meshes[i];
      Impl::MeshSlot& s = g.slots[i];
      s.vertex_offset = static_cast<int>(num_vertices);
      s.num_vertices = static_cast<int>(m.vertices.cols());
      s.index_offset = static_cast<int>(num_indices);
      s.num_triangles = static_cast<int>(m.triangles.size());
      s.uploaded = false;
      num_vertices += m.vertices.cols();
      num_indices += 3 * m.triangles.size();
    }
    if (num_vertices > static_cast<size_t>(std::numeric_limits<int32_t>::max()) ||
        num_indices > static_cast<size_t>(std::numeric_limits<int32_t>::max()))
      throw RenderError("OffscreenRenderer: scene too large (more than 2^31 vertices or indices)");
    if (num_vertices > g.vertex_capacity) {
      glBindBuffer(GL_ARRAY_BUFFER, g.vbo_position);
      glBufferData(GL_ARRAY_BUFFER, 3 * sizeof(float) * num_vertices, nullptr, GL_DYNAMIC_DRAW);
      glBindBuffer(GL_ARRAY_BUFFER, g.vbo_color);
      glBufferData(GL_ARRAY_BUFFER, 3 * sizeof(float) * num_vertices, nullptr, GL_STATIC_DRAW);
      g.vertex_capacity = num_vertices;
      glBindBuffer(GL_ARRAY_BUFFER, g.vbo_position);
      glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
      glEnableVertexAttribArray(0);
      glBindBuffer(GL_ARRAY_BUFFER, g.vbo_color);
      glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 0, nullptr);
    }
    if (num_indices > g.index_capacity) {
      glBufferData(GL_ELEMENT_ARRAY_BUFFER, sizeof(int32_t) * num_indices, nullptr, GL_STATIC_DRAW);
      g.index_capacity = num_indices;
    }
  }

  // per mesh: validate and upload triangles / colours that changed, then positions
  for (size_t i = 0; i < num_meshes; ++i) {
    const SceneMesh& m = scene.meshes[i];
    Impl::MeshSlot& s = g.slots[i];
    if (s.num_vertices == 0) continue;
    const bool triangles_changed =
        !s.uploaded || (s.num_triangles > 0 && std::memcmp(s.triangles.data(), m.triangles.data(),
                                                           sizeof(m.triangles[0]) * m.triangles.size()) != 0);
    if (triangles_changed) {
      for (int t = 0; t < s.num_triangles; ++t)
        for (int c = 0; c < 3; ++c)
          if (m.triangles[t][c] < 0 || m.triangles[t][c] >= s.num_vertices) {
            std::ostringstream os;
            os << "OffscreenRenderer: scene mesh " << i << ", triangle " << t << ": vertex index expected in [0, "
               << s.num_vertices << "), got " << m.triangles[t][c];
            s.uploaded = false;
            throw RenderError(os.str());
          }
      s.triangles = m.triangles;
      if (s.num_triangles > 0)
        glBufferSubData(GL_ELEMENT_ARRAY_BUFFER, sizeof(int32_t) * s.index_offset,
                        sizeof(int32_t) * 3 * s.num_triangles, m.triangles.data());
    }
    if (m.colors.size() != 0 && m.colors.cols() != m.vertices.cols()) {
      std::ostringstream os;
      os << "OffscreenRenderer: scene mesh " << i << ": colors expected empty or 3 x " << m.vertices.cols()
         << ", got 3 x " << m.colors.cols();
      throw RenderError(os.str());
    }
    const bool colors_changed =
        !s.uploaded || s.colors.cols() != m.colors.cols() ||
        (m.colors.size() != 0 && std::memcmp(s.colors.data(), m.colors.data(), sizeof(float) * m.colors.size()) != 0);
    if (colors_changed) {
      s.colors = m.colors;
      if (m.colors.size() != 0) {
        glBindBuffer(GL_ARRAY_BUFFER, g.vbo_color);
        glBufferSubData(GL_ARRAY_BUFFER, 3 * sizeof(float) * s.vertex_offset, sizeof(float) * m.colors.size(),
                        m.colors.data());
      }
    }
    s.uploaded = true;
    glBindBuffer(GL_ARRAY_BUFFER, g.vbo_position);
    glBufferSubData(GL_ARRAY_BUFFER, 3 * sizeof(float) * s.vertex_offset, 3 * sizeof(float) * s.num_vertices,
                    m.vertices.data());
  }

  // draw
  const Eigen::Matrix4f cam_from_world = T_world_cam.inverse(Eigen::Isometry).matrix().cast<float>();
  glUniformMatrix4fv(g.u_cam_from_world, 1, GL_FALSE, cam_from_world.data());
  glBindFramebuffer(GL_FRAMEBUFFER, g.fbo);
  const float background[4] = {scene.background.x(), scene.background.y(), scene.background.z(), 1.0f};
  const float no_depth[4] = {0, 0, 0, 0};
  const float far_depth = 1.0f;
  glClearBufferfv(GL_COLOR, 0, background);
  glClearBufferfv(GL_COLOR, 1, no_depth);
  glClearBufferfv(GL_DEPTH, 0, &far_depth);
  for (size_t i = 0; i < num_meshes; ++i) {
    const SceneMesh& m = scene.meshes[i];
    const Impl::MeshSlot& s = g.slots[i];
    if (s.num_vertices == 0 || s.num_triangles == 0) continue;
    if (m.colors.size() != 0) {
      glEnableVertexAttribArray(1);
    } else {
      glDisableVertexAttribArray(1);
      glVertexAttrib3f(1, m.color.x(), m.color.y(), m.color.z());
    }
    glUniform1f(g.u_depth_bias, m.depth_bias_m);
    glDrawElementsBaseVertex(GL_TRIANGLES, 3 * s.num_triangles, GL_UNSIGNED_INT,
                             reinterpret_cast<const void*>(sizeof(int32_t) * s.index_offset), s.vertex_offset);
  }

  // read back (GL row r = image row r, see the header); z straight into depth_m
  const int w = intrinsics_.width, h = intrinsics_.height;
  const size_t num_pixels = static_cast<size_t>(w) * h;
  frame.width = w;
  frame.height = h;
  frame.rgb.resize(3 * num_pixels);
  frame.depth_m.resize(num_pixels);
  frame.depth_mm.resize(num_pixels);
  glReadBuffer(GL_COLOR_ATTACHMENT0);
  glReadPixels(0, 0, w, h, GL_RGBA, GL_UNSIGNED_BYTE, g.rgba.data());
  glReadBuffer(GL_COLOR_ATTACHMENT1);
  glReadPixels(0, 0, w, h, GL_RED, GL_FLOAT, frame.depth_m.data());
  const GLenum error = glGetError();
  if (error != GL_NO_ERROR) {
    std::ostringstream os;
    os << "OffscreenRenderer: OpenGL error 0x" << std::hex << error << " while rendering";
    throw RenderError(os.str());
  }

  // split colour and |cos|; z = 0 (cleared) -> no surface
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const uint8_t* rgba = g.rgba.data();
  uint8_t* rgb = frame.rgb.data();
  float* depth_m = frame.depth_m.data();
  uint16_t* depth_mm = frame.depth_mm.data();
  float* cosine = view_cosine_.data();
  for (size_t p = 0; p < num_pixels; ++p) {
    rgb[3 * p + 0] = rgba[4 * p + 0];
    rgb[3 * p + 1] = rgba[4 * p + 1];
    rgb[3 * p + 2] = rgba[4 * p + 2];
    const float z = depth_m[p];
    if (z > 0) {
      // round half up by truncation (z > 0; std::nearbyint is a slow libm call here)
      const double mm = std::min(1000.0 * static_cast<double>(z) + 0.5, 65535.0);
      depth_mm[p] = static_cast<uint16_t>(std::max(1, static_cast<int>(mm)));
      cosine[p] = rgba[4 * p + 3] * (1.0f / 255.0f);
    } else {
      depth_m[p] = nan;
      depth_mm[p] = 0;
      cosine[p] = 0;
    }
  }
}

}  // namespace softservo::render
