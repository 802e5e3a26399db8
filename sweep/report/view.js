/* The report's figure view: one plotly.js figure per data set with selectors for the figure kind, the
   metric and the parameter on each axis (drawn in the browser from sweep/report/data.py's columns, offline).

   Kinds: a heat map of a metric over two parameters of a full grid (mean per cell; facets over a third
   parameter; booleans and statuses as categorical colours, the most common category per cell); lines of a
   metric against one parameter, one line per value of a second (a categorical metric: a strip of coloured
   cells, never a line); a scatter of two parameters coloured by a metric; a metric against a metric (a
   Pareto view) coloured by any column; parallel coordinates (every swept parameter and the metric, ticks
   at real values, coloured by any column).

   Non-finite values are drawn nowhere and counted under the figure, with what the model says they mean;
   every colour scale and axis range is computed from the finite values. An inf of a metric that names its
   search limit (Metric.inf_at) is drawn in the lines view at that limit, marked. Rows whose status is not ok
   (diverged, joint_limit, ...) are no results: a metric's means, colours and scales leave them out (counted
   under the figure, by status); a categorical metric shows them as categories of their own ("not ok:
   joint_limit"), never as one of its values. Each status has its own colour (ok green, diverged red, ...). A positive colour field over more
   than two decades is coloured by its log10 (ticks at powers of ten). Axes never use SI prefixes.
   The view records on its element what it drew (data-kind, data-traces, data-colour, data-drawn,
   data-non-finite) and the boxes of its title, toolbar and axis titles (data-boxes), for the page's tests.
   sweep/report/page.py embeds this file in every report.html. */
(function(){
'use strict';
var PAL=['#1f77b4','#d62728','#2ca02c','#ff7f0e','#9467bd','#8c564b','#e377c2','#7f7f7f','#bcbd22','#17becf',
'#aec7e8','#ff9896','#98df8a','#ffbb78','#c5b0d5','#c49c94','#f7b6d2','#c7c7c7','#dbdb8d','#9edae5'];
var BOOL={'false':'#d62728','true':'#1f77b4'}, GREY='rgb(170,170,170)';
var STATUS={ok:'#2ca02c',diverged:'#d62728',joint_limit:'#ff7f0e',unreachable:'#9467bd'};
var STATUS_MORE=['#8c564b','#e377c2','#17becf','#bcbd22','#1f77b4','#7f7f7f','#aec7e8','#c49c94'];
var NOTOK=['rgb(120,120,120)','rgb(175,175,175)','rgb(95,95,95)','rgb(200,200,200)','rgb(145,145,145)'];
var SCALE='Viridis', MAXPTS=5000, MAXLINES=1000, MAXFACETS=8, MAXGROUPS=12, LOGDEC=2, BIGCELLS=20000, MAXGRID=1024;
var KINDS={heatmap:'heat map',lines:'lines',scatter:'parameters scatter',pareto:'metric vs metric',
parallel:'parallel coordinates'};

function decode(t){var b=atob(t.bdata),n=b.length,buf=new ArrayBuffer(n),u=new Uint8Array(buf);
for(var i=0;i<n;i++)u[i]=b.charCodeAt(i);
return t.dtype==='f4'?new Float32Array(buf):t.dtype==='u2'?new Uint16Array(buf):u;}
function fmt(x,d){d=d||4;if(x===Infinity)return 'inf';if(x===-Infinity)return '-inf';if(x!==x)return 'NaN';
if(x===0)return '0';var a=Math.abs(x);
if(a>=1e-4&&a<1e6){return String(parseFloat(x.toPrecision(d)));}
var s=x.toExponential(d-1).split('e');return s[0].replace(/\.?0+$/,'')+'e'+parseInt(s[1],10);}
function esc(s){return String(s).replace(/[&<>"']/g,function(c){return '&#'+c.charCodeAt(0)+';';});}
// a category's colour: a status by its name (others in turn from colours no named status uses), a metric's
// not-ok categories (k beyond its own) in greys, booleans false red / true blue
function catColour(col,k){var c=col.cats[k];
if(col.role==='status'){if(STATUS[c])return STATUS[c];var j=0;for(var i=0;i<k;i++)if(!STATUS[col.cats[i]])j++;
return STATUS_MORE[j%STATUS_MORE.length];}
if(k>=col.cats.length)return NOTOK[(k-col.cats.length)%NOTOK.length];
if(col.cats.length<=2&&BOOL[c])return BOOL[c];return PAL[k%PAL.length];}
function niceTicks(lo,hi,n){if(!(hi>lo))return [lo];var step=Math.pow(10,Math.floor(Math.log10((hi-lo)/n)));
var err=(hi-lo)/n/step;step*=err>=7.5?10:err>=3.5?5:err>=1.5?2:1;var out=[];
for(var v=Math.ceil(lo/step)*step;v<=hi+step*1e-9;v+=step)out.push(Math.abs(v)<step*1e-9?0:v);return out;}

function View(el,data){
this.el=el;this.data=data;this.n=data.n;this.cols={};this.cache={};var self=this;
data.columns.forEach(function(c){self.cols[c.name]=c;});
this.params=data.swept.filter(function(p){return self.cols[p];});
this.metrics=data.columns.filter(function(c){return c.role!=='param';}).map(function(c){return c.name;});
this.numMetrics=this.metrics.filter(function(m){return self.cols[m].kind==='num';});
this.state=Object.assign({},data.view);
this.okMask();
this.build();}
// which rows are results (status ok; every row without a status column) and the labels of the others
View.prototype.okMask=function(){var st=this.cols.status,ok=new Uint8Array(this.n);this.bad=new Int16Array(this.n).fill(-1);
this.badLabels=[];if(!st){ok.fill(1);this.ok=ok;return;}var v=decode(st.data),map={},self=this;
st.cats.forEach(function(c,k){if(c!=='ok'){map[k]=self.badLabels.length;self.badLabels.push(c);}});
for(var i=0;i<this.n;i++){if(st.cats[v[i]]==='ok')ok[i]=1;else if(v[i] in map)this.bad[i]=map[v[i]];}
this.ok=ok;};
// a metric's rows count only where the status is ok; parameters and the status itself count everywhere
View.prototype.counts=function(name){var c=this.cols[name];return !c||c.role!=='metric'?null:this.ok;};
View.prototype.notOkNote=function(rows){var c={},n=0,self=this;
for(var j=0;j<rows.length;j++){var b=this.bad[rows[j]];if(b<0)continue;c[b]=(c[b]||0)+1;n++;}
if(!n)return '';return 'Left out (status not ok, no result): '+n.toLocaleString('en')+(n===1?' row (':' rows (')+
Object.keys(c).map(function(b){return self.badLabels[b]+' '+c[b].toLocaleString('en');}).join(', ')+').';};
View.prototype.notOkRows=function(filter){var out=[];for(var i=0;i<this.n;i++)if(!this.ok[i]&&(!filter||filter(i)))out.push(i);return out;};

View.prototype.values=function(name){if(!this.cache[name])this.cache[name]=decode(this.cols[name].data);
return this.cache[name];};
// value index of every row for a swept parameter (-1: missing), its number of values and tick labels
View.prototype.index=function(p){var key='#'+p;if(this.cache[key])return this.cache[key];
var c=this.cols[p],v=this.values(p),idx=new Int32Array(this.n),res;
if(c.kind==='cat'){for(var i=0;i<this.n;i++)idx[i]=v[i]===255||v[i]===65535?-1:v[i];
res={idx:idx,nv:c.cats.length,ticks:c.cats,coord:c.cats.map(function(_,k){return k;}),cat:true};}
else{var m=new Map();c.values.forEach(function(x,k){m.set(Math.fround(x),k);});
for(var j=0;j<this.n;j++){var k=m.get(v[j]);idx[j]=k===undefined?-1:k;}
res={idx:idx,nv:c.values.length,ticks:c.ticktext,coord:c.values,cat:false,
log:c.values[0]>0&&c.values[c.values.length-1]/c.values[0]>Math.pow(10,LOGDEC)};}
this.cache[key]=res;return res;};
View.prototype.isGrid=function(x,y){var a=this.index(x),b=this.index(y);if(a.nv>MAXGRID||b.nv>MAXGRID)return false;
var seen=new Uint8Array(a.nv*b.nv),n=0;
for(var i=0;i<this.n;i++){if(a.idx[i]<0||b.idx[i]<0)continue;var k=b.idx[i]*a.nv+a.idx[i];if(!seen[k]){seen[k]=1;n++;}}
return n===a.nv*b.nv;};
View.prototype.kinds=function(){var out=[];var np=this.params.length;
if(np>=2)out.push('heatmap');if(np>=1)out.push('lines');if(np>=2)out.push('scatter');
if(this.numMetrics.length>=2)out.push('pareto');if(np>=2)out.push('parallel');return out;};

View.prototype.select=function(key,label,options,groups){var s=document.createElement('select');
s.setAttribute('data-control',key);var self=this;
function add(parent,o){var op=document.createElement('option');op.value=o[0];op.textContent=o[1];parent.appendChild(op);}
if(groups){groups.forEach(function(g){if(!g[1].length)return;var og=document.createElement('optgroup');og.label=g[0];
g[1].forEach(function(o){add(og,o);});s.appendChild(og);});}else options.forEach(function(o){add(s,o);});
s.value=this.state[key]==null?'':this.state[key];
s.addEventListener('change',function(){var old=self.state[key];self.state[key]=s.value||null;
if(key==='metric'&&self.state.colour===old)self.state.colour=self.state.metric;self.draw();});
var l=document.createElement('label');l.textContent=label+' ';l.appendChild(s);l.setAttribute('data-for',key);return l;};
View.prototype.build=function(){var self=this,c=this.cols;
var bar=document.createElement('div');bar.className='controls';
var opt=function(n){return [n,c[n].label];};
var metricGroups=[['headline metrics',this.metrics.filter(function(m){return c[m].role==='metric'&&!c[m].aux;}).map(opt)],
['auxiliary metrics',this.metrics.filter(function(m){return c[m].aux;}).map(opt)],
['status',this.metrics.filter(function(m){return c[m].role==='status';}).map(opt)]];
var params=this.params.map(opt),none=[['','(none)']];
var colourBy=[['parameters',params],['metrics and status',this.metrics.map(opt)]];
this.controls={kind:this.select('kind','figure',this.kinds().map(function(k){return [k,KINDS[k]];})),
metric:this.select('metric','metric',null,metricGroups),
x:this.select('x','x',params),y:this.select('y','y',params),
group:this.select('group','lines per',none.concat(params)),
facet:this.select('facet','facets',none.concat(params)),
metric2:this.select('metric2','y metric',this.numMetrics.map(opt)),
colour:this.select('colour','colour by',null,colourBy)};
for(var k in this.controls)bar.appendChild(this.controls[k]);
this.title=document.createElement('div');this.title.className='figtitle';
this.plot=document.createElement('div');this.plot.className='plot';
this.note=document.createElement('div');this.note.className='note';
this.el.appendChild(bar);this.el.appendChild(this.title);this.el.appendChild(this.plot);this.el.appendChild(this.note);};

View.prototype.show=function(keys){for(var k in this.controls)this.controls[k].style.display=keys.indexOf(k)>=0?'':'none';};
View.prototype.draw=function(){var s=this.state,out;
if(this.kinds().indexOf(s.kind)<0)s.kind=this.kinds()[0];
if(!s.kind){this.title.textContent='Nothing varies: no figure.';return Promise.resolve(0);}
if(!this.cols[s.metric])s.metric=this.metrics[0];
if(this.params.indexOf(s.x)<0)s.x=this.params[0];
if(this.params.indexOf(s.y)<0||s.y===s.x)s.y=this.params.filter(function(p){return p!==s.x;})[0];
for(var k in this.controls){var sel=this.controls[k].querySelector('select');sel.value=s[k]==null?'':s[k];}
this.show({heatmap:['kind','metric','x','y','facet'],lines:['kind','metric','x','group'],scatter:['kind','metric','x','y'],
pareto:['kind','metric','metric2','colour'],parallel:['kind','metric','colour']}[s.kind]);
var fn={heatmap:this.heatmap,lines:this.lines,scatter:this.scatter,pareto:this.pareto,parallel:this.parallel}[s.kind];
try{out=fn.call(this);}catch(e){out={error:String(e)};}
if(out.error){this.title.textContent=out.error;this.note.textContent='';Plotly.purge(this.plot);
this.el.setAttribute('data-kind',s.kind);this.el.setAttribute('data-traces','');return Promise.resolve(0);}
this.title.innerHTML=out.title;this.note.innerHTML=out.notes.filter(Boolean).map(esc).join('<br>');
var layout=Object.assign({template:'simple_white',height:out.height||520,autosize:true,
margin:out.margin||{l:70,r:30,t:34,b:60},font:{size:12},hoverlabel:{namelength:-1}},out.layout);
for(var a in layout)if(/^[xy]axis/.test(a))layout[a]=Object.assign({exponentformat:'power',automargin:true},layout[a]);
var self=this,el=this.el;
el.setAttribute('data-kind',s.kind);el.setAttribute('data-metric',s.metric||'');
el.setAttribute('data-traces',out.data.map(function(t){return t.type||'scatter';}).join(','));
el.setAttribute('data-colour',out.colour||'');el.setAttribute('data-drawn',String(out.drawn));
el.setAttribute('data-non-finite',JSON.stringify(out.nonFinite||{}));
if(out.zrange)el.setAttribute('data-zrange',JSON.stringify(out.zrange));
el.setAttribute('data-bands',JSON.stringify(out.bands||[]));if(out.cells)el.setAttribute('data-cells',JSON.stringify(out.cells));el.setAttribute('data-not-ok',String(out.notOk||0));
el.setAttribute('data-inf-drawn',String(out.infDrawn||0));
return Plotly.react(this.plot,out.data,layout,{displaylogo:false,responsive:true}).then(function(){
self.boxes();return self.plot.querySelector('.main-svg')?1:0;},function(){return 0;});};
View.prototype.boxes=function(){var r=function(e){var b=e.getBoundingClientRect();
return [Math.round(b.left),Math.round(b.top),Math.round(b.right),Math.round(b.bottom)];};
var out={title:r(this.title),plot:r(this.plot),view:r(this.el),modebar:[],labels:[]};
this.plot.querySelectorAll('.modebar').forEach(function(e){out.modebar.push(r(e));});
this.plot.querySelectorAll('.xtitle,.ytitle,.cbtitle text,.legendtitletext,.annotation-text,.g-gtitle')
.forEach(function(e){var b=r(e);if(b[2]>b[0]&&b[3]>b[1])out.labels.push(b);});
this.el.setAttribute('data-boxes',JSON.stringify(out));};

// ---- shared functions: a metric's values, non-finite counts, colour fields ----
View.prototype.countNonFinite=function(v,rows){var c={inf:0,'-inf':0,NaN:0},i,x,n=rows?rows.length:v.length;
for(var j=0;j<n;j++){i=rows?rows[j]:j;x=v[i];if(x===Infinity)c.inf++;else if(x===-Infinity)c['-inf']++;else if(x!==x)c.NaN++;}
var o={};for(var k in c)if(c[k])o[k]=c[k];return o;};
View.prototype.nfText=function(name,counts){var m=this.cols[name].means||{},p=[];
for(var k in counts)p.push(counts[k].toLocaleString('en')+' '+k+(m[k]?' ('+m[k]+')':''));return p.join(', ');};
function colourField(vals){var lo=Infinity,hi=-Infinity,pos=true;
for(var i=0;i<vals.length;i++){var x=vals[i];if(x!==x||x===Infinity||x===-Infinity)continue;if(x<lo)lo=x;if(x>hi)hi=x;if(x<=0)pos=false;}
if(lo===Infinity)return {z:vals,lo:0,hi:1,bar:{}};
if(pos&&hi/lo>Math.pow(10,LOGDEC)){var z=new Float64Array(vals.length);
for(var j=0;j<vals.length;j++){var y=vals[j];z[j]=(y>0&&y<Infinity)?Math.log10(y):NaN;}
var a=Math.floor(Math.log10(lo)),b=Math.ceil(Math.log10(hi)),st=Math.max(1,Math.ceil((b-a)/8)),tv=[],tt=[];
for(var k=a;k<=b;k+=st){tv.push(k);tt.push(fmt(Math.pow(10,k)));}
return {z:z,lo:Math.log10(lo),hi:Math.log10(hi),log:true,bar:{tickvals:tv,ticktext:tt}};}
return {z:vals,lo:lo,hi:hi===lo?lo+1:hi,bar:{exponentformat:'power'}};}
View.prototype.axis=function(p){var ix=this.index(p),c=this.cols[p],ax={title:{text:c.label}};
if(ix.cat){ax.tickmode='array';ax.tickvals=ix.coord;ax.ticktext=ix.ticks.map(function(t){return t.slice(0,18);});ax.zeroline=false;
ax.range=[-0.5,ix.nv-0.5];}
else{if(ix.log)ax.type='log';if(ix.nv<=12){ax.tickmode='array';ax.tickvals=ix.coord;ax.ticktext=ix.ticks;}}
return ax;};
// a heat map's axis: one uniform cell per value (irregular values stay readable), ticks at the values
View.prototype.cellAxis=function(p){var ix=this.index(p),c=this.cols[p],st=Math.max(1,Math.ceil(ix.nv/12)),tv=[],tt=[];
var at=cellCoord(ix);for(var k=0;k<ix.nv;k+=st){tv.push(at[k]);tt.push(String(ix.ticks[k]).slice(0,18));}
var d=ix.nv>1?(at[ix.nv-1]-at[0])/(ix.nv-1):1,ax={title:{text:c.label},range:[at[0]-d/2,at[ix.nv-1]+d/2],zeroline:false,showgrid:false};
if(at===ix.coord&&ix.nv>12)return ax;  // evenly spaced numbers: plotly's own round ticks
return Object.assign(ax,{tickmode:'array',tickvals:tv,ticktext:tt});};
// evenly spaced numbers, or more than 12 on a linear scale, sit at their values (round ticks, the hover shows them);
// anything else one uniform cell per value, ticks at the values
function cellCoord(I){if(!I.cat&&I.nv>12&&!I.log)return I.coord;if(!I.cat&&I.nv>1){var d0=I.coord[1]-I.coord[0],ok=d0>0;
for(var k=2;k<I.nv&&ok;k++){var d=I.coord[k]-I.coord[k-1];if(Math.abs(d-d0)>1e-3*Math.abs(d0))ok=false;}if(ok)return I.coord;}
return I.coord.map(function(_,k){return k;});}
View.prototype.restNote=function(used,maxPer){var self=this,rest=this.params.filter(function(p){return used.indexOf(p)<0;});
return rest.length&&maxPer>1?'Each point or cell is the mean of up to '+maxPer+' rows, over the other swept parameters ('+
rest.map(function(p){return p+', '+self.index(p).nv+' values';}).join('; ')+'); categories: the most common one.':'';};
function maxOf(a){var m=0;for(var i=0;i<a.length;i++)if(a[i]>m)m=a[i];return m;}
View.prototype.drawnNote=function(name,drawn,total,counts,what){
var t=(what||'rows')+' drawn: '+drawn.toLocaleString('en')+' of '+total.toLocaleString('en');
var nf=this.nfText(name,counts);return t+(nf?'. Not drawn: '+nf+'.':'.');};
// a fixed pseudo-random sample in table order (a stride would pick the same sample index in every grid block)
View.prototype.sample=function(rows,cap){if(rows.length<=cap)return rows;var a=rows.slice(),seed=12345;
function rnd(){seed=(seed*1103515245+12345)%2147483648;return seed/2147483648;}
for(var i=0;i<cap;i++){var j=i+Math.floor(rnd()*(a.length-i)),t=a[i];a[i]=a[j];a[j]=t;}
return a.slice(0,cap).sort(function(p,q){return p-q;});};

// ---- heat map (also the strip of a categorical metric in the lines view) ----
View.prototype.heatmap=function(opt){opt=opt||{};var s=this.state,x=opt.x||s.x,y=opt.y===undefined?s.y:opt.y;
var m=s.metric,mc=this.cols[m],facet=opt.noFacet?null:s.facet;
if(facet===x||facet===y)facet=null;
if(y&&!this.isGrid(x,y))return {error:x+' and '+y+' do not form a full grid here: choose another pair, or the parameters scatter.'};
if(facet&&this.index(facet).nv>MAXFACETS)return {error:'facets: '+facet+' has '+this.index(facet).nv+' values (at most '+MAXFACETS+')'};
var X=this.index(x),Y=y?this.index(y):{idx:new Int32Array(this.n),nv:1,ticks:[''],coord:[0],cat:true},pos=cellCoord;
var F=facet?this.index(facet):{idx:new Int32Array(this.n),nv:1,ticks:['']};
var okOnly=mc.role==='metric',labels=mc.kind==='cat'?mc.cats.concat(okOnly?this.badLabels.map(function(l){return 'not ok: '+l;}):[]):[];
var nx=X.nv,ny=Y.nv,nf=F.nv,N=nx*ny*nf,v=this.values(m),cat=mc.kind==='cat',nc=labels.length,nown=cat?mc.cats.length:0,left=[];
var sum=new Float64Array(N),cnt=new Float64Array(N),infc=new Int32Array(N),ninf=new Int32Array(N),cc=cat?new Int32Array(N*nc):null;
var counts={},drawn=0,i,k;
for(i=0;i<this.n;i++){var a=X.idx[i],b=Y.idx[i],f=F.idx[i];if(a<0||b<0||f<0)continue;k=(f*ny+b)*nx+a;var val=v[i];
if(okOnly&&!this.ok[i]){if(cat&&this.bad[i]>=0){cc[k*nc+nown+this.bad[i]]++;drawn++;}else if(!cat)left.push(i);continue;}
if(cat){if(val<nown){cc[k*nc+val]++;drawn++;}else counts.missing=(counts.missing||0)+1;continue;}
if(val===Infinity){infc[k]++;counts.inf=(counts.inf||0)+1;}else if(val===-Infinity){ninf[k]++;counts['-inf']=(counts['-inf']||0)+1;}
else if(val!==val){counts.NaN=(counts.NaN||0)+1;}else{sum[k]+=val;cnt[k]++;drawn++;}}
var z=new Float64Array(N),hov=[],cells={};for(k=0;k<N;k++){if(cat){var best=-1,bn=0,tot=0;
for(var c=0;c<nc;c++){tot+=cc[k*nc+c];if(cc[k*nc+c]>bn){bn=cc[k*nc+c];best=c;}}z[k]=best<0?NaN:best;
hov.push(best<0?'no rows':labels[best]+' '+bn+' of '+tot);if(best>=0)cells[labels[best]]=(cells[labels[best]]||0)+1;}
else z[k]=cnt[k]?sum[k]/cnt[k]:NaN;}
var field=cat?null:colourField(z),data=[],layout={},cols=nf<=4?nf:Math.ceil(nf/2),rows=Math.ceil(nf/cols),gap=0.04,ann=[];
var colorscale,cmin,cmax,bar,bands=null;
// categories: one band of the colour bar each, of its own colour, its label at the band's centre
if(cat){colorscale=[];bands=[];for(c=0;c<nc;c++){var col=catColour(mc,c);colorscale.push([c/nc,col]);colorscale.push([(c+1)/nc,col]);
bands.push({label:labels[c],colour:col,lo:c-0.5,hi:c+0.5,tick:c});}
cmin=-0.5;cmax=nc-0.5;bar={tickmode:'array',tickvals:labels.map(function(_,j){return j;}),ticktext:labels,ticks:'',
len:Math.min(1,0.12*nc+0.1),title:{text:mc.label,side:'right'}};}
else{colorscale=SCALE;cmin=field.lo;cmax=field.hi;bar=Object.assign({title:{text:mc.label+(field.log?' (log scale)':''),side:'right'}},field.bar);}
layout.coloraxis={colorscale:colorscale,cmin:cmin,cmax:cmax,colorbar:bar};
var fmtv=cat?null:function(q){return fmt(q);},shownMk={},big=N>BIGCELLS,PX=pos(X),PY=pos(Y);
for(var fi=0;fi<nf;fi++){var zz=[],cd=[],mk={inf:[[],[]],'-inf':[[],[]]},r0=Math.floor(fi/cols),c0=fi%cols;
for(var b2=0;b2<ny;b2++){var row=[],crow=[];for(var a2=0;a2<nx;a2++){k=(fi*ny+b2)*nx+a2;
row.push(cat?z[k]:field.z[k]);if(!big)crow.push(cat?hov[k]:(cnt[k]?fmtv(z[k])+(cnt[k]>1?' (mean of '+cnt[k]+')':''):
(infc[k]?'inf':ninf[k]?'-inf':'no finite value')));
if(!cat&&!cnt[k]&&(infc[k]||ninf[k])){var w0=infc[k]>=ninf[k]?'inf':'-inf';mk[w0][0].push(PX[a2]);mk[w0][1].push(PY[b2]);}}zz.push(row);cd.push(crow);}
var sfx=fi?String(fi+1):'';
var tr={type:'heatmap',x:PX,y:PY,z:zz,coloraxis:'coloraxis',xaxis:'x'+sfx,yaxis:'y'+sfx};
if(big)tr.hovertemplate=esc(x)+' %{x}<br>'+(y?esc(y)+' %{y}<br>':'')+esc(m)+(field&&field.log?' (log10)':'')+' %{z:.4~g}<extra></extra>';
else{tr.customdata=cd;tr.text=Y.coord.map(function(_,b){return X.coord.map(function(_,a){return esc(x)+' '+X.ticks[a]+(y?'<br>'+esc(y)+' '+Y.ticks[b]:'');});});
tr.hovertemplate='%{text}<br>'+esc(m)+' %{customdata}<extra></extra>';}
data.push(tr);
['inf','-inf'].forEach(function(w1){if(!mk[w1][0].length)return;data.push({type:'scatter',mode:'markers',x:mk[w1][0],y:mk[w1][1],
xaxis:'x'+sfx,yaxis:'y'+sfx,legendgroup:w1,showlegend:!shownMk[w1],name:w1+((mc.means||{})[w1]?': '+mc.means[w1]:'')+' (no finite value in the cell)',
marker:{symbol:w1==='inf'?'triangle-up':'triangle-down',size:9,color:'white',line:{color:'black',width:1}},hoverinfo:'name'});shownMk[w1]=1;});
var w=(1-gap*(cols-1))/cols,h=(1-gap*(rows-1)-(facet?0.05*rows:0))/rows,x0=c0*(w+gap),y1=1-r0*(h+gap+(facet?0.05:0))-(facet?0.05:0);
layout['xaxis'+sfx]=Object.assign(this.cellAxis(x),{domain:[x0,x0+w],anchor:'y'+sfx});
layout['yaxis'+sfx]=Object.assign(y?this.cellAxis(y):{showticklabels:false,title:{text:''}},{domain:[y1-h,y1],anchor:'x'+sfx});
if(c0>0)layout['yaxis'+sfx].showticklabels=false;
if(r0<rows-1){layout['xaxis'+sfx].title={text:''};layout['xaxis'+sfx].showticklabels=false;}if(c0>0)layout['yaxis'+sfx].title={text:''};
if(facet)ann.push({text:esc(facet)+' = '+esc(F.ticks[fi])+(this.cols[facet].unit&&this.cols[facet].unit!=='-'?' '+esc(this.cols[facet].unit):''),
xref:'paper',yref:'paper',x:x0+w/2,y:y1+0.01,xanchor:'center',yanchor:'bottom',showarrow:false,font:{size:12}});}
layout.annotations=ann;layout.legend={orientation:'h',x:0,y:-0.12*(facet?1:1.4),yanchor:'top'};
var used=[x];if(y)used.push(y);if(facet)used.push(facet);
var title=esc(mc.label)+' over '+esc(x)+(y?' and '+esc(y):'')+(facet?', facets: '+esc(facet):'');
return {data:data,layout:layout,height:facet?Math.max(520,300*rows+120):520,title:title,colour:cat?'categorical':'continuous',
drawn:drawn,nonFinite:counts,bands:bands,cells:cat?cells:null,notOk:left.length,zrange:cat?null:[field.log?Math.pow(10,field.lo):field.lo,field.log?Math.pow(10,field.hi):field.hi],
notes:[this.drawnNote(m,drawn,this.n,counts),this.notOkNote(left),
cat?'Colour: '+mc.name+' (the most common value per cell)'+(okOnly&&this.badLabels.length?'; rows whose status is not ok are categories of their own (grey), not values of '+mc.name:'')+'.':'',
this.restNote(used,cat?maxOf(rowsPer(cc,nc)):maxOf(cnt))]};};
function rowsPer(cc,nc){var out=new Int32Array(cc.length/nc);for(var k=0;k<out.length;k++)for(var c=0;c<nc;c++)out[k]+=cc[k*nc+c];return out;}

// ---- lines ----
View.prototype.lines=function(){var s=this.state,m=s.metric,mc=this.cols[m],x=s.x,g=s.group;
if(g===x)g=null;if(g&&this.index(g).nv>MAXGROUPS)return {error:'lines per '+g+': '+this.index(g).nv+' values (at most '+MAXGROUPS+'); use the heat map'};
if(mc.kind==='cat'){var out=this.heatmap({x:x,y:g||null,noFacet:true});if(!out.error)out.title+=' (a strip per value: categories are not lines)';return out;}
var X=this.index(x),G=g?this.index(g):{idx:new Int32Array(this.n),nv:1,ticks:['']},v=this.values(m),nx=X.nv,ng=G.nv;
var sum=new Float64Array(nx*ng),cnt=new Float64Array(nx*ng),counts={},drawn=0,left=[],okOnly=mc.role==='metric';
// an inf of a metric with a search limit (Metric.inf_at) is drawn at the row's limit, marked
var lim=mc.inf_at_data?decode(mc.inf_at_data):null,isum=new Float64Array(nx*ng),icnt=new Float64Array(nx*ng),infDrawn=0;
for(var i=0;i<this.n;i++){var a=X.idx[i],b=G.idx[i];if(a<0||b<0)continue;var val=v[i];
if(okOnly&&!this.ok[i]){left.push(i);continue;}
if(val===Infinity&&lim&&lim[i]===lim[i]){isum[b*nx+a]+=lim[i];icnt[b*nx+a]++;infDrawn++;drawn++;}
else if(val===Infinity)counts.inf=(counts.inf||0)+1;else if(val===-Infinity)counts['-inf']=(counts['-inf']||0)+1;
else if(val!==val)counts.NaN=(counts.NaN||0)+1;else{sum[b*nx+a]+=val;cnt[b*nx+a]++;drawn++;}}
var data=[],gc=g?this.cols[g]:null,infName='inf: '+((mc.means||{}).inf||'no finite value')+' (drawn at '+(mc.inf_at||'the limit')+', marked)';
for(var b2=0;b2<ng;b2++){var ys=[],ix=[],iy=[];for(var a2=0;a2<nx;a2++){var k=b2*nx+a2;
// a point of only inf rows sits at their limit (the line goes through it); a point with finite rows at their mean
ys.push(cnt[k]?sum[k]/cnt[k]:icnt[k]?isum[k]/icnt[k]:null);if(icnt[k]){ix.push(X.coord[a2]);iy.push(isum[k]/icnt[k]);}}
var colour=!g?PAL[0]:G.cat?PAL[b2%PAL.length]:seqColour(ng>1?b2/(ng-1):0.5);
data.push({type:'scatter',mode:X.cat?'markers':'lines+markers',x:X.coord,y:ys,name:g?G.ticks[b2]:mc.label,connectgaps:false,
line:{color:colour,width:1.6},marker:{size:X.cat?10:6,color:colour},
hovertemplate:esc(x)+' %{x}<br>'+esc(m)+' %{y:.4~g}'+(g?'<br>'+esc(g)+' '+esc(G.ticks[b2]):'')+'<extra></extra>'});
if(ix.length)data.push({type:'scatter',mode:'markers',x:ix,y:iy,name:infName,legendgroup:'inf',showlegend:!data.some(function(t){return t.legendgroup==='inf';}),
marker:{symbol:'triangle-up',size:11,color:'white',line:{color:colour,width:2}},
hovertemplate:esc(x)+' %{x}<br>'+esc(m)+' inf: '+esc((mc.means||{}).inf||'')+' (drawn at '+esc(mc.inf_at||'')+' %{y:.4~g})<extra></extra>'});}
var layout={xaxis:this.axis(x),yaxis:{title:{text:mc.label}},showlegend:!!g||infDrawn>0,
legend:{title:{text:g?gc.label:''},x:1.02,y:1,xanchor:'left'}};
var used=[x];if(g)used.push(g);
return {data:data,layout:layout,title:esc(mc.label)+' against '+esc(x)+(g?', a line per value of '+esc(g):''),
colour:g?(G.cat?'categorical':'sequential'):'',drawn:drawn,nonFinite:counts,notOk:left.length,infDrawn:infDrawn,
notes:[this.drawnNote(m,drawn,this.n,counts),infDrawn?infDrawn.toLocaleString('en')+' of them inf ('+((mc.means||{}).inf||'')+
'), drawn at '+mc.inf_at+' (triangles; a point of only such rows sits at the limit).':'',this.notOkNote(left),this.restNote(used,maxOf(cnt))]};};
function seqColour(t){var stops=[[68,1,84],[59,82,139],[33,145,140],[94,201,98],[253,231,37]];t=0.85*t;
var p=t*(stops.length-1),i=Math.min(stops.length-2,Math.floor(p)),f=p-i,c=stops[i],d=stops[i+1];
return 'rgb('+[0,1,2].map(function(j){return Math.round(c[j]+(d[j]-c[j])*f);}).join(',')+')';}

// ---- scatter of two columns coloured by a third (parameters scatter, metric vs metric) ----
View.prototype.points=function(xn,yn,cn,title){var self=this,xv=this.values(xn),yv=this.values(yn),
xc=this.cols[xn],yc=this.cols[yn],cc=this.cols[cn],cv=this.values(cn),rows=[],counts={},i;
var xi=xc.role==='param'?this.index(xn):null,yi=yc.role==='param'?this.index(yn):null;
function fin(x){return x===x&&x!==Infinity&&x!==-Infinity;}
// a metric on an axis places only the ok rows; a metric as the colour greys the others (no result)
var posOk=xc.role==='metric'||yc.role==='metric',colOk=cc.role==='metric',left=[];
var all=[];for(i=0;i<this.n;i++){if(posOk&&!this.ok[i]){left.push(i);continue;}if(!fin(xv[i])||!fin(yv[i]))continue;all.push(i);}
var pairsLost=this.n-left.length-all.length,greyed=colOk?all.filter(function(i){return !self.ok[i];}):[];
if(colOk)all=all.filter(function(i){return self.ok[i];});
var nfColour=cc.kind==='num'?this.countNonFinite(cv,all):{};
var shown=this.sample(all,MAXPTS),data=[],cx=function(i){return xi&&xi.cat?xi.idx[i]:xv[i];},cy=function(i){return yi&&yi.cat?yi.idx[i]:yv[i];};
var greyShown=this.sample(greyed,MAXPTS);
if(greyShown.length)this.badLabels.forEach(function(lab,b){var r=greyShown.filter(function(i){return self.bad[i]===b;});if(!r.length)return;
data.push({type:'scatter',mode:'markers',x:r.map(cx),y:r.map(cy),name:'status '+lab+' (no '+cn+')',
marker:{size:6,symbol:'square-open',color:NOTOK[b%NOTOK.length]}});});
var colour;
if(cc.kind==='cat'){colour='categorical';cc.cats.forEach(function(lab,k){var r=shown.filter(function(i){return cv[i]===k;});
if(!r.length)return;data.push({type:'scatter',mode:'markers',x:r.map(cx),y:r.map(cy),name:cc.name+': '+lab,
marker:{size:6,color:catColour(cc,k),opacity:0.85}});});}
else{colour='continuous';var fr=shown.filter(function(i){return fin(cv[i]);}),f=colourField(fr.map(function(i){return cv[i];}));
data.push({type:'scatter',mode:'markers',x:fr.map(cx),y:fr.map(cy),customdata:fr.map(function(i){return fmt(cv[i]);}),showlegend:false,
marker:{size:6,color:Array.from(f.z),colorscale:SCALE,cmin:f.lo,cmax:f.hi,showscale:true,
colorbar:Object.assign({title:{text:cc.label+(f.log?' (log scale)':''),side:'right'}},f.bar)},
hovertemplate:esc(xn)+' %{x}<br>'+esc(yn)+' %{y}<br>'+esc(cn)+' %{customdata}<extra></extra>'});
['inf','-inf','NaN'].forEach(function(kind,j){var r=shown.filter(function(i){var c=cv[i];
return kind==='inf'?c===Infinity:kind==='-inf'?c===-Infinity:c!==c;});if(!r.length)return;
var mean=(cc.means||{})[kind];data.push({type:'scatter',mode:'markers',x:r.map(cx),y:r.map(cy),
name:cn+' '+kind+(mean?': '+mean:''),marker:{size:7,symbol:['triangle-up','triangle-down','x'][j],color:GREY}});});}
var ax=function(n,idx){return n&&idx?self.axis(n):{title:{text:self.cols[n].label}};};
var notes=['Points drawn: '+(shown.length+greyShown.length).toLocaleString('en')+' of '+this.n.toLocaleString('en')+' rows'+
(shown.length<all.length?' (a fixed random sample of the '+all.length.toLocaleString('en')+' drawable)':'')+'.',this.notOkNote(left),
greyShown.length?'Drawn grey (status not ok: no '+cn+'): '+greyShown.length.toLocaleString('en')+' rows.':''];
if(pairsLost){var lost={};[xn,yn].forEach(function(n){if(self.cols[n].kind==='num'){var c=self.countNonFinite(self.values(n));
if(Object.keys(c).length)lost[n]=self.nfText(n,c);}});
notes.push('Not drawn (no finite position): '+pairsLost.toLocaleString('en')+' rows; '+Object.keys(lost).map(function(n){return n+': '+lost[n];}).join('; ')+'.');}
if(Object.keys(nfColour).length)notes.push('Drawn grey (non-finite '+cn+'): '+this.nfText(cn,nfColour)+'.');
return {data:data,layout:{xaxis:ax(xn,xi),yaxis:ax(yn,yi),legend:{orientation:'h',x:0,y:-0.16,yanchor:'top'}},title:title,colour:colour,
drawn:shown.length+greyShown.length,nonFinite:cc.kind==='num'?nfColour:{},notOk:left.length+greyed.length,notes:notes};};
View.prototype.scatter=function(){var s=this.state;return this.points(s.x,s.y,s.metric,
esc(s.y)+' against '+esc(s.x)+', coloured by '+esc(this.cols[s.metric].label));};
View.prototype.pareto=function(){var s=this.state,a=this.cols[s.metric].kind==='num'?s.metric:this.numMetrics[0];s.metric=a;
var b=this.numMetrics.indexOf(s.metric2)>=0&&s.metric2!==a?s.metric2:this.numMetrics.filter(function(m){return m!==a;})[0];s.metric2=b;
var c=this.cols[s.colour]?s.colour:(this.cols.status?'status':this.params[0]);s.colour=c;
return this.points(a,b,c,esc(this.cols[b].label)+' against '+esc(this.cols[a].label)+', coloured by '+esc(c));};

// ---- parallel coordinates: one axis per swept parameter and the metric, ticks at real values ----
View.prototype.parallel=function(){var self=this,s=this.state,m=s.metric,cn=this.cols[s.colour]?s.colour:m;s.colour=cn;
var axes=this.params.concat(this.params.indexOf(m)<0?[m]:[]),na=axes.length,rows=this.sample(Array.from({length:this.n},function(_,i){return i;}),MAXLINES);
var scaled=[],ann=[],shapes=[],extra={};
axes.forEach(function(name,j){var c=self.cols[name],v=self.values(name),f,ticks=[],pos;
if(c.kind==='cat'){var nc=Math.max(1,c.cats.length-1);pos=function(x){return x>=c.cats.length?NaN:c.cats.length>1?x/nc:0.5;};
ticks=c.cats.map(function(t,k){return [pos(k),t.slice(0,14)];});}
else{var lo=Infinity,hi=-Infinity,posv=true;for(var i=0;i<self.n;i++){var x=v[i];if(x!==x||x===Infinity||x===-Infinity)continue;
if(c.role==='metric'&&!self.ok[i])continue;
if(x<lo)lo=x;if(x>hi)hi=x;if(x<=0)posv=false;}if(lo===Infinity){lo=0;hi=1;}
var log=posv&&hi/lo>Math.pow(10,LOGDEC),L=log?Math.log10(lo):lo,H=log?Math.log10(hi):hi;if(H===L){H=L+1;L=L-0;}
pos=function(x){if(x===Infinity){extra[j+'inf']=1;return 1.08;}if(x===-Infinity){extra[j+'-inf']=1;return -0.08;}
if(x!==x)return NaN;return ((log?Math.log10(x):x)-L)/(H-L);};
var tv=log?niceTicks(L,H,5).filter(function(t){return Math.abs(t-Math.round(t))<1e-9;}).map(function(t){return Math.pow(10,t);}):niceTicks(lo,hi,5);
if(c.role==='param'&&c.values.length<=8)tv=c.values;
ticks=tv.map(function(t){return [pos(t),c.role==='param'&&c.values.length<=8?c.ticktext[c.values.indexOf(t)]:fmt(t,3)];});}
scaled.push(rows.map(function(i){return c.role==='metric'&&!self.ok[i]?NaN:pos(v[i]);}));
ticks.forEach(function(t){if(t[0]<-0.01||t[0]>1.01)return;ann.push({x:j,y:t[0],text:esc(t[1]),showarrow:false,xanchor:'right',xshift:-4,font:{size:10},xref:'x',yref:'y'});
shapes.push({type:'line',x0:j-0.03,x1:j,y0:t[0],y1:t[0],line:{color:'#222',width:1},xref:'x',yref:'y'});});
if(extra[j+'inf'])ann.push({x:j,y:1.08,text:'inf',showarrow:false,xanchor:'right',xshift:-4,font:{size:10}});
if(extra[j+'-inf'])ann.push({x:j,y:-0.08,text:'-inf',showarrow:false,xanchor:'right',xshift:-4,font:{size:10}});
shapes.push({type:'line',x0:j,x1:j,y0:0,y1:1,line:{color:'#222',width:1.2},xref:'x',yref:'y'});});
var cc=this.cols[cn],cv=this.values(cn),data=[],bands,colour;
if(cc.kind==='cat'){colour='categorical';bands=cc.cats.map(function(lab,k){return {name:cn+': '+lab,colour:catColour(cc,k),rows:[]};});
bands.push({name:cn+': missing',colour:GREY,rows:[]});var nb=bands.length;
if(cc.role==='metric')this.badLabels.forEach(function(lab,b){bands.push({name:'status '+lab+' (no '+cn+')',colour:NOTOK[b%NOTOK.length],rows:[]});});
rows.forEach(function(i,r){if(cc.role==='metric'&&!self.ok[i]&&self.bad[i]>=0){bands[nb+self.bad[i]].rows.push(r);return;}
var k=cv[i];bands[k<cc.cats.length?k:cc.cats.length].rows.push(r);});}
else{colour='continuous';var okc=cc.role!=='metric'?null:this.ok,f=colourField(rows.map(function(i){return okc&&!okc[i]?NaN:cv[i];})),NB=16;bands=[];
for(var b=0;b<NB;b++)bands.push({name:'',colour:seqColour(b/(NB-1)/0.85*0.85),rows:[]});bands.push({name:cn+' non-finite',colour:GREY,rows:[]});
bands.push({name:'status not ok (no '+cn+')',colour:NOTOK[0],rows:[]});
rows.forEach(function(i,r){if(okc&&!okc[i]){bands[NB+1].rows.push(r);return;}var z=f.z[r];if(z!==z||z===Infinity||z===-Infinity){bands[NB].rows.push(r);return;}
bands[Math.min(NB-1,Math.max(0,Math.floor((z-f.lo)/(f.hi-f.lo)*NB)))].rows.push(r);});
data.push({type:'scatter',mode:'markers',x:[0],y:[0.5],hoverinfo:'skip',showlegend:false,marker:{size:1,opacity:0,color:[f.lo],cmin:f.lo,cmax:f.hi,
colorscale:[[0,seqColour(0)],[0.5,seqColour(0.5)],[1,seqColour(1)]],showscale:true,colorbar:Object.assign({title:{text:cc.label+(f.log?' (log scale)':''),side:'right'}},f.bar)}});}
bands.forEach(function(bd){if(!bd.rows.length)return;var xs=[],ys=[];bd.rows.forEach(function(r){for(var j=0;j<na;j++){xs.push(j);ys.push(scaled[j][r]);}xs.push(null);ys.push(null);});
data.push({type:'scatter',mode:'lines',x:xs,y:ys,line:{color:bd.colour,width:0.8},opacity:0.6,hoverinfo:'skip',name:bd.name,showlegend:!!bd.name});});
var okm=rows.filter(function(i){return self.cols[m].role!=='metric'||self.ok[i];});
var counts=this.cols[m].kind==='num'?this.countNonFinite(this.values(m),okm):{};
var layout={shapes:shapes,annotations:ann,showlegend:bands.some(function(b){return b.name&&b.rows.length>0;}),
legend:{orientation:'h',x:0,y:-0.14,yanchor:'top'},
xaxis:{tickmode:'array',tickvals:axes.map(function(_,j){return j;}),ticktext:axes.map(function(n){return esc(self.cols[n].label);}),
range:[-0.5,na-0.7],showgrid:false,zeroline:false,showline:false,ticks:'',side:'top',automargin:true},
yaxis:{visible:false,range:[-0.12,1.12]}};
return {data:data,layout:layout,margin:{l:40,r:30,t:80,b:40},title:'Parallel coordinates: the swept parameters and '+esc(this.cols[m].label)+', coloured by '+esc(cn),
colour:colour,drawn:rows.length,nonFinite:counts,notes:['Rows drawn: '+rows.length.toLocaleString('en')+' of '+this.n.toLocaleString('en')+
(rows.length<this.n?' (a fixed random sample)':'')+'.',this.cols[m].role==='metric'?this.notOkNote(rows).replace('Left out','Off the '+m+' axis'):'',Object.keys(counts).length?m+' non-finite (drawn at the ends of its axis, marked inf / -inf; NaN: the line stops): '+this.nfText(m,counts)+'.':'']};};

function fromHash(){var h={};(location.hash||'').replace(/^#/,'').split('&').forEach(function(p){var kv=p.split('=');
if(kv[0])h[decodeURIComponent(kv[0])]=decodeURIComponent(kv[1]||'');});return h;}
window.addEventListener('load',function(){var t0=performance.now(),hash=fromHash(),jobs=[];
document.querySelectorAll('[data-view]').forEach(function(el,k){
var data=JSON.parse(document.getElementById(el.getAttribute('data-view')).textContent),v=new View(el,data);
if(k===0)for(var key in hash)if(key in v.controls)v.state[key]=hash[key]||null;
jobs.push(v.draw());});
Promise.all(jobs).then(function(drawn){var ok=drawn.reduce(function(a,b){return a+b;},0);
var im=document.querySelectorAll('img');for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}
var r=function(e){if(!e)return null;var b=e.getBoundingClientRect();return [Math.round(b.left),Math.round(b.top),Math.round(b.right),Math.round(b.bottom)];};
document.body.setAttribute('data-first-screen',JSON.stringify({summary:r(document.getElementById('summary')),
figure:r(document.querySelector('[data-view] .plot'))}));
document.body.setAttribute('data-load-ms',String(Math.round(performance.now())));
document.body.setAttribute('data-draw-ms',String(Math.round(performance.now()-t0)));
document.body.setAttribute('data-figures-rendered',ok+'/'+(drawn.length+im.length));});});
})();
