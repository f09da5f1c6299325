// CGAL runner of the comparison: Surface_mesh_deformation (ORIGINAL_ARAP and
// SPOKES_AND_RIMS), 10 iterations from the rest pose, on one mesh's
// scenarios.
//
//   cgal_arap MESH.obj SCENARIO.json OUTDIR [REPS]
//
// Region of interest: every vertex; control vertices: the scenario's fixed
// vertices (kept at rest) and its handles (moved to their targets). Timed
// with std::chrono, medians of REPS runs (default 5):
// - precompute_s: construction of the deformation object, ROI and control
//   insertion and preprocess() (weights, factorization);
// - solve_s: set_target_position for the handles and deform(10, 0) on a
//   freshly preprocessed object (rest pose as the initial guess).
// Writes OUTDIR/cgal_<method>_<scenario>.f64 (raw little-endian f64, #V x 3)
// and prints one JSON line per (method, scenario).
#include <CGAL/Simple_cartesian.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_deformation.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

using Kernel = CGAL::Simple_cartesian<double>;
using Point = Kernel::Point_3;
using Mesh = CGAL::Surface_mesh<Point>;
using VI = Mesh::Vertex_index;

constexpr unsigned kIterations = 10;

// --- a minimal JSON reader (objects, arrays, numbers, strings, literals) ---
struct Json {
  enum Kind { Null, Bool, Num, Str, Arr, Obj } kind = Null;
  double num = 0;
  std::string str;
  std::vector<Json> arr;
  std::map<std::string, Json> obj;
  const Json &operator[](const std::string &k) const {
    auto it = obj.find(k);
    if (it == obj.end()) throw std::runtime_error("missing key " + k);
    return it->second;
  }
};

class JsonParser {
 public:
  explicit JsonParser(const std::string &s) : s_(s) {}
  Json parse() {
    Json v = value();
    ws();
    if (i_ != s_.size()) fail("trailing data");
    return v;
  }

 private:
  const std::string &s_;
  size_t i_ = 0;
  [[noreturn]] void fail(const char *m) {
    throw std::runtime_error(std::string("json: ") + m + " at " + std::to_string(i_));
  }
  void ws() {
    while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) ++i_;
  }
  char peek() {
    ws();
    if (i_ >= s_.size()) fail("unexpected end");
    return s_[i_];
  }
  void expect(char c) {
    if (peek() != c) fail("unexpected character");
    ++i_;
  }
  std::string string() {
    expect('"');
    std::string out;
    while (i_ < s_.size() && s_[i_] != '"') {
      if (s_[i_] == '\\') {
        ++i_;
        if (i_ >= s_.size()) fail("bad escape");
        if (s_[i_] == 'u') {  // not needed for the data here: keep as text
          out += "\\u";
        } else {
          out += s_[i_];
        }
      } else {
        out += s_[i_];
      }
      ++i_;
    }
    expect('"');
    return out;
  }
  Json value() {
    Json v;
    char c = peek();
    if (c == '{') {
      v.kind = Json::Obj;
      ++i_;
      if (peek() == '}') { ++i_; return v; }
      for (;;) {
        std::string k = string();
        expect(':');
        v.obj[k] = value();
        if (peek() == ',') { ++i_; continue; }
        expect('}');
        return v;
      }
    }
    if (c == '[') {
      v.kind = Json::Arr;
      ++i_;
      if (peek() == ']') { ++i_; return v; }
      for (;;) {
        v.arr.push_back(value());
        if (peek() == ',') { ++i_; continue; }
        expect(']');
        return v;
      }
    }
    if (c == '"') {
      v.kind = Json::Str;
      v.str = string();
      return v;
    }
    for (const char *lit : {"true", "false", "null"}) {
      size_t n = std::char_traits<char>::length(lit);
      if (s_.compare(i_, n, lit) == 0) {
        i_ += n;
        v.kind = lit[0] == 'n' ? Json::Null : Json::Bool;
        v.num = lit[0] == 't';
        return v;
      }
    }
    const char *start = s_.c_str() + i_;
    char *end = nullptr;
    v.num = std::strtod(start, &end);
    if (end == start) fail("bad value");
    v.kind = Json::Num;
    i_ += static_cast<size_t>(end - start);
    return v;
  }
};

std::string slurp(const std::string &path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// --- input ---
Mesh read_obj(const std::string &path) {
  std::istringstream in(slurp(path));
  Mesh m;
  std::string line;
  std::vector<VI> vs;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string tag;
    ls >> tag;
    if (tag == "v") {
      double x, y, z;
      ls >> x >> y >> z;
      vs.push_back(m.add_vertex(Point(x, y, z)));
    } else if (tag == "f") {
      std::vector<VI> f;
      std::string tok;
      while (ls >> tok) {
        long i = std::stol(tok.substr(0, tok.find('/')));
        f.push_back(vs.at(i > 0 ? i - 1 : static_cast<long>(vs.size()) + i));
      }
      for (size_t k = 1; k + 1 < f.size(); ++k)
        if (m.add_face(f[0], f[k], f[k + 1]) == Mesh::null_face())
          throw std::runtime_error("non-manifold face in " + path);
    }
  }
  return m;
}

struct Scenario {
  std::string name;
  std::vector<Point> targets;
};

struct Case {
  std::vector<VI> fixed, handles;
  std::vector<Scenario> scenarios;
};

Case read_scenarios(const std::string &path) {
  Json doc = JsonParser(slurp(path)).parse();
  Case c;
  for (const Json &v : doc["fixed"].arr) c.fixed.push_back(VI(static_cast<Mesh::size_type>(v.num)));
  for (const Json &v : doc["handles"].arr) c.handles.push_back(VI(static_cast<Mesh::size_type>(v.num)));
  for (const Json &s : doc["scenarios"].arr) {
    Scenario sc{s["name"].str, {}};
    for (const Json &t : s["handle_targets"].arr)
      sc.targets.emplace_back(t.arr.at(0).num, t.arr.at(1).num, t.arr.at(2).num);
    if (sc.targets.size() != c.handles.size()) throw std::runtime_error("target count differs");
    c.scenarios.push_back(std::move(sc));
  }
  return c;
}

// --- runs ---
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

template <CGAL::Deformation_algorithm_tag Tag>
void run(const char *method, const std::string &mesh_name, const Mesh &rest, const Case &c,
         const std::string &outdir, int reps) {
  using Deform = CGAL::Surface_mesh_deformation<Mesh, CGAL::Default, CGAL::Default, Tag>;
  // The deformation object holds a reference to its mesh: one mesh per object.
  auto prepare = [&](Mesh &m) {
    auto d = std::make_unique<Deform>(m);
    d->insert_roi_vertices(m.vertices().begin(), m.vertices().end());
    for (VI v : c.fixed) d->insert_control_vertex(v);
    for (VI v : c.handles) d->insert_control_vertex(v);
    if (!d->preprocess()) throw std::runtime_error("preprocess failed");
    return d;
  };
  std::vector<double> pre;
  for (int r = 0; r < reps; ++r) {
    Mesh m = rest;
    auto t = std::chrono::steady_clock::now();
    auto d = prepare(m);
    pre.push_back(seconds_since(t));
  }
  double t_pre = median(pre);
  for (const Scenario &s : c.scenarios) {
    std::vector<double> solve;
    Mesh out;
    for (int r = 0; r < reps; ++r) {
      Mesh m = rest;
      auto d = prepare(m);
      auto t = std::chrono::steady_clock::now();
      for (size_t k = 0; k < c.handles.size(); ++k) d->set_target_position(c.handles[k], s.targets[k]);
      d->deform(kIterations, 0.0);
      solve.push_back(seconds_since(t));
      d.reset();
      out = m;
    }
    std::string path = outdir + "/cgal_" + method + "_" + s.name + ".f64";
    std::ofstream f(path, std::ios::binary);
    for (VI v : out.vertices()) {
      const Point &p = out.point(v);
      double xyz[3] = {p.x(), p.y(), p.z()};
      f.write(reinterpret_cast<const char *>(xyz), sizeof xyz);
    }
    if (!f) throw std::runtime_error("cannot write " + path);
    std::printf(
        "{\"mesh\": \"%s\", \"scenario\": \"%s\", \"library\": \"cgal\", \"method\": \"%s\", "
        "\"iterations\": %u, \"precompute_s\": %.9g, \"solve_s\": %.9g, \"positions\": \"%s\", "
        "\"n_vertices\": %zu, \"n_faces\": %zu, \"reps\": %d}\n",
        mesh_name.c_str(), s.name.c_str(), method, kIterations, t_pre, median(solve), path.c_str(),
        static_cast<size_t>(rest.number_of_vertices()), static_cast<size_t>(rest.number_of_faces()),
        reps);
    std::fflush(stdout);
  }
}

int main(int argc, char **argv) {
  if (argc != 4 && argc != 5) {
    std::cerr << "usage: cgal_arap MESH.obj SCENARIO.json OUTDIR [REPS]\n";
    return 2;
  }
  try {
    std::string obj = argv[1];
    std::string name = obj.substr(obj.find_last_of('/') + 1);
    name = name.substr(0, name.rfind('.'));
    int reps = argc == 5 ? std::max(1, std::atoi(argv[4])) : 5;
    Mesh rest = read_obj(obj);
    Case c = read_scenarios(argv[2]);
    for (VI v : c.fixed)
      if (static_cast<Mesh::size_type>(v) >= rest.number_of_vertices()) throw std::runtime_error("bad fixed id");
    for (VI v : c.handles)
      if (static_cast<Mesh::size_type>(v) >= rest.number_of_vertices()) throw std::runtime_error("bad handle id");
    run<CGAL::ORIGINAL_ARAP>("arap_spokes", name, rest, c, argv[3], reps);
    run<CGAL::SPOKES_AND_RIMS>("arap_spokes_and_rims", name, rest, c, argv[3], reps);
  } catch (const std::exception &e) {
    std::cerr << "cgal_arap: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
