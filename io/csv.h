// CSV (RFC 4180) as softservo writes it: the one C++ reader and field quoting. The
// run index runs.csv is written with CsvField (tools/sweep/runner.cc) and read back with
// ParseCsv (tools/report/collect.cc); timeseries.csv is written by io::TimeseriesCsv and
// read, in C++, nowhere (Python: tools/softservo_csv.py).
#pragma once

#include <string>
#include <vector>

namespace softservo::io {

// Rows of fields: quoted fields with "" escapes, \n, \r\n or \r line ends; blank lines skipped.
std::vector<std::vector<std::string>> ParseCsv(const std::string& text);

// text as one CSV field: as is, or quoted (with "" escapes) if it holds , " \n or \r.
std::string CsvField(const std::string& text);

}  // namespace softservo::io
