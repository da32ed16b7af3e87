#include "io/xdmf_writer.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <stdexcept>

namespace plugflow {
namespace {

std::string xml_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

// A HyperSlab selecting frame `frame` of a [frames, n, width] dataset
// (width 0: a [frames, n] dataset).
void hyperslab(std::ostream& out, const std::string& indent, const std::string& h5, const char* element,
               const char* number_type, int precision, std::size_t frame, std::size_t frames, std::size_t n,
               int width) {
  const std::string dims = width > 0 ? std::to_string(n) + " " + std::to_string(width) : std::to_string(n);
  out << indent << "<DataItem ItemType=\"HyperSlab\" Dimensions=\"" << dims << "\" Type=\"HyperSlab\">\n";
  if (width > 0) {
    out << indent << "  <DataItem Dimensions=\"3 3\" Format=\"XML\">" << frame << " 0 0 1 1 1 1 " << n << ' '
        << width << "</DataItem>\n";
  } else {
    out << indent << "  <DataItem Dimensions=\"3 2\" Format=\"XML\">" << frame << " 0 1 1 1 " << n
        << "</DataItem>\n";
  }
  out << indent << "  <DataItem Dimensions=\"" << frames << ' ' << n;
  if (width > 0) out << ' ' << width;
  out << "\" NumberType=\"" << number_type << "\" Precision=\"" << precision << "\" Format=\"HDF\">" << h5
      << ":/particles/grains/" << element << "/value</DataItem>\n";
  out << indent << "</DataItem>\n";
}

}  // namespace

void write_xdmf(const std::string& xmf_path, const std::string& h5_filename, std::size_t n_grains,
                const std::vector<double>& frame_times) {
  const std::string h5 = xml_escape(h5_filename);
  const std::size_t frames = frame_times.size();
  std::ostringstream out;
  out.precision(17);
  out << "<?xml version=\"1.0\" ?>\n"
      << "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
      << "<Xdmf Version=\"2.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n"
      << "  <Domain>\n"
      << "    <Grid Name=\"grains\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (std::size_t k = 0; k < frames; ++k) {
    const std::string in = "          ";
    out << "      <Grid Name=\"frame " << k << "\" GridType=\"Uniform\">\n"
        << "        <Time Value=\"" << frame_times[k] << "\"/>\n"
        << "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n_grains
        << "\" NodesPerElement=\"1\"/>\n"
        << "        <Geometry GeometryType=\"XYZ\">\n";
    hyperslab(out, in, h5, "position", "Float", 8, k, frames, n_grains, 3);
    out << "        </Geometry>\n"
        << "        <Attribute Name=\"velocity\" AttributeType=\"Vector\" Center=\"Node\">\n";
    hyperslab(out, in, h5, "velocity", "Float", 8, k, frames, n_grains, 3);
    out << "        </Attribute>\n"
        << "        <Attribute Name=\"omega\" AttributeType=\"Vector\" Center=\"Node\">\n";
    hyperslab(out, in, h5, "omega", "Float", 8, k, frames, n_grains, 3);
    out << "        </Attribute>\n"
        << "        <Attribute Name=\"id\" AttributeType=\"Scalar\" Center=\"Node\">\n";
    hyperslab(out, in, h5, "id", "Int", 8, k, frames, n_grains, 0);
    out << "        </Attribute>\n"
        << "      </Grid>\n";
  }
  out << "    </Grid>\n"
      << "  </Domain>\n"
      << "</Xdmf>\n";

  const std::string text = out.str();
  const std::string tmp = xmf_path + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) throw std::runtime_error(tmp + ": cannot create: " + std::strerror(errno));
  const bool written = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  const int saved = errno;
  if (std::fclose(f) != 0 || !written) {
    std::remove(tmp.c_str());
    throw std::runtime_error(tmp + ": cannot write: " + std::strerror(written ? errno : saved));
  }
  if (std::rename(tmp.c_str(), xmf_path.c_str()) != 0) {
    const int e = errno;
    std::remove(tmp.c_str());
    throw std::runtime_error(xmf_path + ": cannot replace: " + std::strerror(e));
  }
}

}  // namespace plugflow
